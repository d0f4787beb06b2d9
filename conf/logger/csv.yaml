# CSV metrics in <run>/csv/metrics.csv (no dependencies, offline, read by ev2hands.report).
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
