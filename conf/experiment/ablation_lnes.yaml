# @package _global_
# Table 3, row "LNES": EventHands-style LNES image + ResNet-18-style CNN, no segmentation, no IAL.
defaults:
  - override /representation: lnes
  - override /attention: none
  - override /seg: none
  - override /ial: disabled
name: ablation_lnes
tags: [ablation, table3, lnes]
