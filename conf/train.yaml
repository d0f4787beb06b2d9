# Training, validation and test of one Ev2Hands run (or a sweep of them).
#   python -m ev2hands                                   # the full model (EC + attention + L_seg + IAL)
#   python -m ev2hands +experiment=ablation_seg          # one ablation = one composed run
#   python -m ev2hands -m '+experiment=glob(ablation_*)' # one run directory per row of Table 3
#   python -m ev2hands scale=paper trainer=gpu           # paper scale (model, batch 128, lr 5e-5, 8e5 steps)
# Experiments are appended with '+experiment=NAME' (conf/experiment/); they are not in this list on purpose.
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - representation: ec
  - augment: default   # raw-event + geometric augmentation of the train split (conf/augment/)
  - model: small
  - attention: feature_wise
  - rotation: axis_angle
  - seg: supervised
  - ial: enabled
  - loss: synthetic
  - finetune: none      # after data and loss: finetune=real overrides both
  - trainer: cpu
  - callbacks: default
  - logger: csv
  - scale: cpu
  - optional local: default

name: ev2hands        # run name: experiment presets set their own (logger group, run-folder suffix)
tags: [dev]
seed: 0
train: true
test: true
tta: none             # test stage only: none | mirror (each window and its mirror, averaged: ~2x the
                      # test time; ev2hands.model.tta, docs/training.md "Mirror test-time augmentation")
ckpt_path: null       # resume a run exactly (weights, optimiser, step) from a Lightning checkpoint
init_from: null       # fine-tuning: load weights only from this checkpoint, fresh optimiser and step 0
strict_init: true     # init_from: every tensor must match (false: load what matches, list the rest)
optimized_metric: val/r_auc   # model selection on the validation split (never test); returned to sweepers
output_prior: true    # start the regressors at the training split's mean MANO parameters (faster CPU training)
prior_samples: 2048   # training windows averaged for the prior and the mean-pose baseline

hydra:
  run:
    dir: ${paths.log_dir}/${name}/runs/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.log_dir}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${name}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [trainer, logger, callbacks, hydra.run.dir, hydra.sweep.dir, data.root]
