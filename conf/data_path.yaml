# The data path on its own (the training config composes the same groups):
#   python -m ev2hands.data data=synthetic representation=lnes data.root=DIR
defaults:
  - data: synthetic
  - representation: ec
  - augment: none
  - _self_

seed: 0
num_batches: 2
