# @package _global_
# Paper scale (Sec. 4): the paper network, Adam lr 5e-5, batch 128, 8e5 iterations. Use with trainer=gpu
# or trainer=ddp:   python -m ev2hands scale=paper trainer=gpu data.root=DIR data.num_workers=8
defaults:
  - override /model: paper
data:
  batch_size: 128
trainer:
  max_steps: 800000
  val_check_interval: 10000
