# Training-only augmentations, applied to the train split's raw events before the representation is built.
# Raw events (paper supplement): noise, position/time offsets, polarity swaps, dropout, speed jitter.
noise_fraction: 0.03
position_jitter_px: 1
time_jitter_us: 100
polarity_swap_prob: 0.05
dropout_prob: 0.05
window_scale_range: [0.75, 1.33]
# Geometric, label-consistent (synthetic data only: events and GT move together; docs/data.md):
rotate_deg: 180     # camera roll about the optical axis, uniform in ±rotate_deg (0: off)
tilt_deg: 10        # camera pitch and yaw, each uniform in ±tilt_deg (0: off)
mirror_prob: 0.5    # horizontal mirror about the principal point; swaps the left and the right hand
