# @package _global_
# Table 3, row "EC + Attention + L_seg + IAL": the full Ev2Hands model.
defaults:
  - override /representation: ec
  - override /attention: feature_wise
  - override /seg: supervised
  - override /ial: enabled
name: ablation_ial
tags: [ablation, table3, ial]
