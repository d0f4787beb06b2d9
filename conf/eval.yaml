# Re-test a checkpoint into the same run files (metrics.json, test_predictions.npz, PCK curves):
#   python -m ev2hands.evaluate ckpt_path=RUN/checkpoints/best.ckpt [data=real data.root=DIR]
#   python -m ev2hands.evaluate data.root=DIR output_dir=DIR   (no ckpt_path: the shipped pretrained model)
# The representation, network and loss come from the checkpoint; data and trainer from here. The test
# windows (data.window, count, window_us, ...) are the checkpoint's run's, for the same datamodule, unless
# given on the command line or data_windows=config.
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - representation: ec
  - augment: none
  - trainer: cpu
  - logger: none

name: eval
seed: 0
ckpt_path: null       # null: the shipped pretrained model (ev2hands.pretrained_checkpoint(), docs/pretrained.md)
output_dir: null      # where the files go; null: <the checkpoint's run dir>/eval (shipped model: ./eval_pretrained)
tta: none             # none | mirror: also run each window's mirror and average (ev2hands.model.tta)
data_windows: checkpoint  # checkpoint | config: whose windowing the test split is cut with

hydra:
  run:
    dir: ${paths.log_dir}/eval/runs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
