# @package _global_
# Fine-tuning on real Ev2Hands-R-format recordings (paper Sec. 3.4 "Training on Real Data", Table 4):
# real data, the real-data loss set (2D reprojection with each recording's own intrinsics, no L_seg),
# weights from init_from (a synthetic run's checkpoint), fresh optimiser. Paper: 1.5e4 iterations.
# Learning rate: the model group's finetune_lr. The paper uses 5e-5 for both stages, and so does scale=paper
# (model=paper). The CPU scale (model=small) pre-trains at 1e-3 (cosine to 5e-5) and fine-tunes at 1e-4, a
# tenth of its own pre-training peak, with a CPU budget of steps. Not measured on real data (docs/training.md).
defaults:
  - override /data: real
  - override /loss: real
  - override /augment: none   # the geometric options are synthetic-only (real items carry no MANO GT)
finetune:
  name: real
model:
  optimizer:
    lr: ${model.optimizer.finetune_lr}
