# @package _global_
# The CPU demo (make demo): the full model at small size on the quick synthetic set, ~10 minutes on
# 2 cores. Fewer points per cloud and a short schedule. Measured (docs/benchmarks.md): validation R-AUC
# rises 0.52 -> 0.61, but the test split stays below the mean-pose baseline so far.
defaults:
  - override /representation: ec
  - override /attention: feature_wise
  - override /seg: supervised
  - override /ial: enabled
name: quickstart
tags: [quickstart]
data:
  root: ${paths.data_dir}/synthetic/quick
  batch_size: 16
representation:
  num_points: 1024
trainer:
  max_steps: 1200
  val_check_interval: 300
  limit_val_batches: 20
