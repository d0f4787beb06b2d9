# CPU training (the default): float32, one process.
defaults:
  - default
accelerator: cpu
devices: 1
