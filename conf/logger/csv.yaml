# CSV metrics in <run>/csv/metrics.csv (no dependencies, offline, read by ev2hands.report). A run resumed
# in the same folder keeps the earlier rows (replaced ones move to metrics.replaced.csv; training/run_io.py).
csv:
  _target_: ev2hands.training.run_io.HistoryCSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
