# The data path on its own (the training config composes the same groups):
#   python -m ev2hands.data data=synthetic representation=lnes data.root=DIR
# It only reads: no Hydra output folder, no log file (logging goes to stdout).
defaults:
  - data: synthetic
  - representation: ec
  - augment: none
  - override hydra/job_logging: stdout
  - _self_

seed: 0
num_batches: 2

hydra:
  output_subdir: null
  job:
    chdir: false
  run:
    dir: .
