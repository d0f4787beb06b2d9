# @package _global_
# Table 3, row "EC + Attention": feature-wise attention, segmentation not supervised, no IAL.
defaults:
  - override /representation: ec
  - override /attention: feature_wise
  - override /seg: none
  - override /ial: disabled
name: ablation_att
tags: [ablation, table3, attention]
