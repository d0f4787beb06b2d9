# Checkpoints in <run>/checkpoints: best.ckpt (by the validation metric), last.ckpt; a learning-rate
# monitor; a progress bar. Model selection never looks at the test split.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: ${optimized_metric}
  mode: max
  save_last: true
  save_top_k: 1
  auto_insert_metric_name: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
