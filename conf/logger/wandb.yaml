# Weights & Biases, offline by default (sync later: wandb sync <run>/wandb/offline-run-*).
# Each run of a sweep is its own wandb run (the trainer calls wandb.finish() after every job).
defaults:
  - csv
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: ev2hands
  name: ${name}
  group: ${name}
  tags: ${tags}
  offline: true
  log_model: false
