# @package _global_
# Table 4, row "... + FT": the full model fine-tuned on real Ev2Hands-R-format recordings.
#   python -m ev2hands +experiment=finetune_real init_from=SYNTHETIC_RUN/checkpoints/best.ckpt data.root=DIR
# Model selection on the validation subjects (never the test ones; the official code selected on test).
defaults:
  - override /representation: ec
  - override /attention: feature_wise
  - override /seg: supervised
  - override /ial: enabled
  - override /finetune: real
name: finetune_real
tags: [finetune, table4]
data:
  train_subjects: [3, 4]
  val_subjects: [2]
  test_subjects: [1, 5]
trainer:
  max_steps: 15000
  val_check_interval: 1000
