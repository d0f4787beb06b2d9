# CSV + TensorBoard + wandb (offline) at once.
defaults:
  - csv
  - tensorboard
  - wandb
