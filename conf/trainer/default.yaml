# Any lightning.pytorch.Trainer argument can be set from the command line: trainer.max_steps=2, ...
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
devices: 1
max_steps: 3000
max_epochs: -1
val_check_interval: 500
check_val_every_n_epoch: null
limit_val_batches: 1.0
limit_test_batches: 1.0
log_every_n_steps: 10
gradient_clip_val: 1.0
deterministic: false
precision: 32-true
num_sanity_val_steps: 0
enable_progress_bar: true
enable_model_summary: true
