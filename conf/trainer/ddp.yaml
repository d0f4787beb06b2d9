# Lightning DDP: several GPUs and/or nodes (EpochSampler splits each epoch across ranks).
#   python -m ev2hands scale=paper trainer=ddp trainer.devices=4 trainer.num_nodes=2
defaults:
  - default
accelerator: gpu
devices: -1
strategy: ddp
precision: bf16-mixed
num_nodes: 1
sync_batchnorm: true
