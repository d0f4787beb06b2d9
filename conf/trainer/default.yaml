# Every lightning.pytorch.Trainer argument is listed, so any can be set without '+':
#   trainer.max_steps=2 trainer.fast_dev_run=true trainer.limit_val_batches=5 trainer.precision=bf16-mixed
# (logger and callbacks come from the logger/ and callbacks/ groups).
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
strategy: auto
devices: 1
num_nodes: 1
precision: 32-true
fast_dev_run: false
max_epochs: -1
min_epochs: null
max_steps: 3000
min_steps: null
max_time: null
limit_train_batches: null
limit_val_batches: 1.0
limit_test_batches: 1.0
limit_predict_batches: null
overfit_batches: 0.0
val_check_interval: 500
check_val_every_n_epoch: null   # null: validate every val_check_interval steps, across epochs
num_sanity_val_steps: 0
log_every_n_steps: 10
enable_checkpointing: null
enable_progress_bar: true
enable_model_summary: true
accumulate_grad_batches: 1
gradient_clip_val: 1.0
gradient_clip_algorithm: null
deterministic: false
benchmark: null
inference_mode: true
use_distributed_sampler: true
profiler: null
detect_anomaly: false
barebones: false
plugins:                   # checkpoints written atomically inside the run folder (not via /tmp)
  - _target_: ev2hands.training.run_io.AtomicCheckpointIO
sync_batchnorm: false
reload_dataloaders_every_n_epochs: 0
