# @package _global_
# Table 3, row "Event Cloud (EC)": EC into PointNet++, no attention, no L_seg, no IAL.
defaults:
  - override /representation: ec
  - override /attention: none
  - override /seg: none
  - override /ial: disabled
name: ablation_ec
tags: [ablation, table3, ec]
