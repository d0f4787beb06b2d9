# No training augmentation (every option off; the keys exist so that e.g. augment.rotate_deg=30 works).
noise_fraction: 0.0
position_jitter_px: 0
time_jitter_us: 0
polarity_swap_prob: 0.0
dropout_prob: 0.0
window_scale_range: null
rotate_deg: 0
tilt_deg: 0
mirror_prob: 0
