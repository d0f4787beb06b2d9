# @package _global_
# The shipped model's CPU recipe (issue 17, docs/pretrained.md): the quickstart's network and switches
# (ablation_switches) trained for the world, for hours on 2 cores, resumable in pieces:
#   python -m ev2hands.generate size=quick output_dir=data/synthetic/quick          # variety, hand-free clips
#   python -m ev2hands +experiment=pretrain_cpu hydra.run.dir=logs/pretrain_cpu     # first piece
#   python -m ev2hands +experiment=pretrain_cpu hydra.run.dir=logs/pretrain_cpu \
#       ckpt_path=logs/pretrain_cpu/checkpoints/last.ckpt                           # every next piece
#   python -m ev2hands.export_pretrained logs/pretrain_cpu/checkpoints/best.ckpt    # ship it
# Unlike the quickstart: the wide size=quick mix (pose prior, single hands, hand-free clips, views and
# distances: presence learns "no hand"), the default augmentation (roll ±180°, tilt ±10°, mirror, raw-event
# noise; the roll narrowed to ±45°, see augment below) and 20,000 steps with no time limit.
# Like the quickstart since 2026-12-20: no intersection loss and no interhand terms (docs/training.md,
# "What the CPU demo learns from the switches": with both off val R-AUC 0.754 against 0.617 at 700 / 900
# steps, and the step is ~1.8x faster without the intersection loss).
defaults:
  - override /augment: default
  - override /representation: ec
  - override /attention: feature_wise_concat
  - override /rotation: rot6d
  - override /seg: supervised
  - override /ial: disabled
name: pretrain_cpu
tags: [pretrain, cpu]
attention:
  seg_key_grad: false
model:
  net:
    global_context: true
data:
  root: ${paths.data_dir}/synthetic/quick
  batch_size: 16
  window: count
  count: 2048
  count_stride: 512
  max_val_windows: 400
representation:
  num_points: 1024
augment:
  rotate_deg: 45   # the quick set's views already roll ±20°; at ±180° a CPU run did not learn the rotations
loss:
  seg_class_weights: [1.0, 1.0, 1.0, 1.0]
  weights:
    interhand_shape: 0.0
    interhand_joints: 0.0
    interhand_transl: 0.0
    joints: 0.03
    joints_rel: 0.5
    mano_orient: 0.0
    mano_pose: 0.0
    mano_shape: 0.0
    mano_transl: 0.0
trainer:
  max_steps: 20000
  max_time: null
  val_check_interval: 1000
  limit_val_batches: 1.0
