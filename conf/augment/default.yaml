# Training-only raw-event augmentations (paper supplement: noise, position/time offsets, polarity swaps).
noise_fraction: 0.03
position_jitter_px: 1
time_jitter_us: 100
polarity_swap_prob: 0.05
dropout_prob: 0.05
window_scale_range: [0.75, 1.33]
