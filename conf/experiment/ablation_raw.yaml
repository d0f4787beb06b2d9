# @package _global_
# Table 3, row "Raw events": each event a point (x, y, t, p) into PointNet++, no attention/L_seg/IAL.
defaults:
  - override /representation: raw
  - override /attention: none
  - override /seg: none
  - override /ial: disabled
name: ablation_raw
tags: [ablation, table3, raw]
