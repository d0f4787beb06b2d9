# DAVIS346 calibrated against the real recordings in ../shared/real_events/davis346_* with
# `python -m ev2hands.events.stats` (numbers and how they were measured: docs/sim_to_real.md).
# Nominal values; `randomize` draws each sequence's values (docs/event_simulator.md, "Sensor model").
name: davis346
threshold_pos: 0.25        # ON contrast threshold (log units)
threshold_neg: 0.25        # OFF contrast threshold (log units)
threshold_sigma: 0.03      # per-pixel threshold mismatch σ (log units, fixed pattern)
refractory_us: 1000        # dead time after an event (µs); real p1 same-pixel interval 1.2-2.2 ms
refractory_noise: true     # the dead time also follows noise events
shot_noise_hz: 0.03        # background activity per pixel (Hz), ON/OFF 50/50
leak_hz: 0.015             # leak events per pixel (Hz), ON
hot_pixel_fraction: 2.0e-4 # share of hot pixels (≈ 18; about half fire fast enough to be detected, real: 8)
hot_pixel_rate_hz: 30.0    # median hot-pixel rate (Hz); rates log-uniform in [1/3, 3]× (real detected median 42 Hz)
cutoff_hz: 300.0           # photoreceptor bandwidth at full intensity (Hz)
cutoff_min_fraction: 0.05  # bandwidth floor as a share of cutoff_hz (the dimmest pixels)
flicker_hz: 100.0          # mains flicker frequency (Hz) when a sequence has flicker
flicker_depth: 0.0         # no flicker nominally (the real DAVIS clips show none); see randomize
noise_label: 3             # shot/leak/hot-pixel events get label 3 ("no class")
log_eps: 1.0e-4
randomize:                 # per sequence; rates log-uniform, the rest uniform
  threshold: [0.18, 0.35]
  asymmetry: [0.8, 1.25]   # C+/C-
  threshold_sigma: [0.01, 0.05]
  refractory_us: [600, 2000]
  shot_noise_hz: [0.01, 0.1]
  leak_hz: [0.005, 0.05]
  hot_pixel_fraction: [1.0e-4, 4.0e-4]
  hot_pixel_rate_hz: [15.0, 45.0]
  cutoff_hz: [100.0, 1000.0]
  flicker_probability: 0.1  # then depth uniform in flicker_depth
  flicker_hz: [100.0, 120.0]
  flicker_depth: [0.02, 0.15]
