# @package _global_
# CPU scale (the default): the small network, batches of 16, a few thousand steps.
data:
  batch_size: 16
trainer:
  max_steps: 3000
  val_check_interval: 500
