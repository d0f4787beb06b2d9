# @package _global_
# One row beyond Table 3 (issue 16 §4): the full model (ablation_ial: EC + attention + L_seg + IAL) with the
# switches beyond the paper that won on the CPU demo (docs/training.md, "What the CPU demo learns from the
# switches"): regressors that read [F ‖ H], a continuous 6D rotation, attention keys detached from the
# regression, the backbone's global feature in the regressor heads, segmentation classes weighted equally.
defaults:
  - override /representation: ec
  - override /attention: feature_wise_concat
  - override /rotation: rot6d
  - override /seg: supervised
  - override /ial: enabled
name: ablation_switches
tags: [ablation, switches]
attention:
  seg_key_grad: false
model:
  net:
    global_context: true
loss:
  seg_class_weights: [1.0, 1.0, 1.0, 1.0]
