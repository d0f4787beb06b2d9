# One GPU with bf16 mixed precision (paper scale: combine with scale=paper).
defaults:
  - default
accelerator: gpu
devices: 1
precision: bf16-mixed
