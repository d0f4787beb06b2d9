# The paper's network (about 4.5 M parameters): PointNet++ SA-MSG 512/128 + global SA + 3 FP layers,
# segmentation head, feature-wise attention, per-hand mini-PointNet++ regressors. Paper: Adam, lr 5e-5.
defaults:
  - small
  - _self_
net:
  size: paper
optimizer:
  lr: 5.0e-5
  finetune_lr: 5.0e-5   # the paper's one learning rate, also for fine-tuning on Ev2Hands-R
scheduler:
  name: none
