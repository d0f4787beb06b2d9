# Checkpoints in <run>/checkpoints: best.ckpt (by the validation metric), last.ckpt; a learning-rate
# monitor; a progress bar. Model selection never looks at the test split.
model_checkpoint:
  _target_: ev2hands.training.run_io.RunCheckpoint   # ModelCheckpoint, silent after a non-finite stop
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: ${optimized_metric}
  mode: max
  save_last: false     # last.ckpt comes from last_checkpoint: Lightning >= 2.6 writes save_last's copy only
  save_top_k: 1        # when a top-k checkpoint is saved at the same step (a stale last.ckpt otherwise)
  auto_insert_metric_name: false
last_checkpoint:       # every validation / epoch end: the latest weights, optimiser and loop state (resume)
  _target_: ev2hands.training.run_io.RunCheckpoint   # ModelCheckpoint, silent after a non-finite stop
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  save_last: false
  enable_version_counter: false
  auto_insert_metric_name: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
