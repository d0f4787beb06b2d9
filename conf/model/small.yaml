# CPU-sized network: same architecture as the paper's, fewer centroids and narrower layers.
net:
  name: ${representation.network}
  size: small
  in_channels: ${representation.channels}
  attention: ${attention.name}
  rotation: ${rotation.name}
  seg_key_grad: ${attention.seg_key_grad}     # false: the attention's keys are detached segmentation logits
  global_context: false     # true: each regressor head also reads the backbone's global feature  # conf/rotation: axis_angle (paper) | rot6d (continuous 6D rotation output)
  num_pca_comps: 6
  presence: true
  hand_model_path: null     # MANO_*.pkl folder | standin | null (EV2HANDS_MANO_DIR or the stand-in); the dataset's
optimizer:
  name: adam                # adam | adamw
  lr: 1.0e-3
  weight_decay: 0.0
  finetune_lr: 1.0e-4       # finetune=real's lr at this size (docs/training.md, "Fine-tuning learning rate")
scheduler:
  name: cosine              # none | cosine (to 5% of lr over trainer.max_steps) | step
  warmup_steps: 50
  step_size: 10000
  gamma: 0.5
presence_threshold: 0.5
