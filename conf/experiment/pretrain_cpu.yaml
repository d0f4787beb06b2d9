# @package _global_
# The shipped model's CPU recipe (issue 17, docs/pretrained.md): the quickstart's network and switches
# (ablation_switches) trained for the world, for hours on 2 cores, resumable in pieces:
#   python -m ev2hands.generate -m size=pretrain 'shard=range(0,18)' hydra/launcher=joblib \
#       hydra.launcher.n_jobs=2 output_dir=data/synthetic/pretrain                   # ~13 min on 2 cores
#   python -m ev2hands.generate size=pretrain stage=manifest output_dir=data/synthetic/pretrain
#   python -m ev2hands +experiment=pretrain_cpu hydra.run.dir=logs/pretrain_cpu     # first piece
#   python -m ev2hands +experiment=pretrain_cpu hydra.run.dir=logs/pretrain_cpu \
#       ckpt_path=logs/pretrain_cpu/checkpoints/last.ckpt                           # every next piece
#   python -m ev2hands.calibrate_presence ...                                       # docs/pretrained.md
#   python -m ev2hands.export_pretrained logs/pretrain_cpu/checkpoints/best.ckpt    # ship it
# Unlike the quickstart: the wide size=quick mix with 4x its training clips (size=pretrain: pose prior, single
# hands, hand-free clips, views and distances: presence learns "no hand"), the mirror and the raw-event noise
# of the default augmentation but no camera roll or tilt (see augment below) and 12,500 steps with no time
# limit. How the shipped model was actually trained, piece by piece: docs/pretrained.md (piece 5: 4,000 more
# steps from step 12,500 on a second, disjoint size=pretrain set, seed=5, trainer.max_steps=16500; pieces 7
# and 9: init_from the previous piece with representation.counts=normalized, 4,000 steps each on the seed-0
# and seed-5 sets). Counts stay `raw` here because pieces 1-5 were trained so; raw counts taught the network
# that a slow real hand (pixels firing many times per window) is background, so a new run should add
# representation.counts=normalized from its first piece (docs/sim_to_real.md, "Events per pixel in a window").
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
  root: ${paths.data_dir}/synthetic/pretrain
  batch_size: 16
  window: count
  count: 2048
  count_stride: 512
  max_val_windows: 400
representation:
  num_points: 1024
augment:
  # The size's views already roll ±20°. On top of them a ±45° roll and ±10° tilt kept the training error at
  # ~68 mm (the mean pose's) for 4,000 steps; without them it fell to 53 mm in the next 1,750 (docs/pretrained.md).
  rotate_deg: 0
  tilt_deg: 0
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
  max_steps: 12500
  max_time: null
  val_check_interval: 1000
  limit_val_batches: 1.0
