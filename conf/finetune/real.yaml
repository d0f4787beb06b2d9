# @package _global_
# Fine-tuning on real Ev2Hands-R-format recordings (paper Sec. 3.4 "Training on Real Data", Table 4):
# real data, the real-data loss set (2D reprojection with each recording's own intrinsics, no L_seg),
# weights from init_from (a synthetic run's checkpoint), fresh optimiser. Paper: 1.5e4 iterations.
defaults:
  - override /data: real
  - override /loss: real
  - override /augment: none   # the geometric options are synthetic-only (real items carry no MANO GT)
finetune:
  name: real
model:
  optimizer:
    lr: 1.0e-4
