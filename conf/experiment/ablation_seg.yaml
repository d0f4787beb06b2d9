# @package _global_
# Table 3, row "EC + Attention + L_seg": segmentation supervised, no IAL.
defaults:
  - override /representation: ec
  - override /attention: feature_wise
  - override /seg: supervised
  - override /ial: disabled
name: ablation_seg
tags: [ablation, table3, seg]
