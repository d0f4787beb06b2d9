# DAVIS240C (240 x 180 px) calibrated against the real EDAT24 recording in
# ../shared/real_events/edat24_place_davis240c/ (a hand and forearm over a workbench, jAER .npy, read with
# flip_y=True) with `python -m ev2hands.events.stats` (numbers and commands: docs/sim_to_real.md, "DAVIS240C").
# Use it with the DAVIS240 camera and the jittered sub-frame grid:
#   python -m ev2hands.generate sensor=davis240c camera.preset=davis240 +sampling.grid_jitter=1 ...
# Against davis346.yaml: more background activity (real isolated share 0.13, 0.32 Hz/px), C+ below C-
# (real ON fraction 0.64), twice the hot pixels at ~3x the rate (real: 15 detected, median 85 Hz, 1.3 % of
# the events), a slightly longer dead time (real p1 1.38 ms), and 100 Hz light flicker in half the
# sequences (the real clip: OFF events lock to 100 Hz with vector strength 0.71, the event rate peaks at
# 200 Hz: lamps on 50 Hz mains). Not modelled: the real clip's odd columns fire 1.9x the events of the
# even ones (column imbalance -0.31).
name: davis240c
threshold_pos: 0.19        # ON contrast threshold (log units)
threshold_neg: 0.30        # OFF contrast threshold (log units); C+/C- = 0.63
threshold_sigma: 0.03      # per-pixel threshold mismatch σ (log units, fixed pattern)
refractory_us: 1200        # dead time after an event (µs); real p1 same-pixel interval 1.38 ms
refractory_noise: true     # the dead time also follows noise events
shot_noise_hz: 0.1         # background activity per pixel (Hz), ON/OFF 50/50
leak_hz: 0.04              # leak events per pixel (Hz), ON
hot_pixel_fraction: 4.0e-4 # share of hot pixels (≈ 17 of 43,200; real: 15 detected)
hot_pixel_rate_hz: 95.0    # median hot-pixel rate (Hz); rates log-uniform in [1/3, 3]x (real detected median 85 Hz)
cutoff_hz: 300.0           # photoreceptor bandwidth at full intensity (Hz)
cutoff_min_fraction: 0.05  # bandwidth floor as a share of cutoff_hz (the dimmest pixels)
flicker_hz: 100.0          # light flicker (Hz) when a sequence has flicker: 50 Hz mains
flicker_depth: 0.0         # nominal: none; see randomize
noise_label: 3             # shot/leak/hot-pixel events get label 3 ("no class")
log_eps: 1.0e-4
randomize:                 # per sequence; rates log-uniform, the rest uniform
  threshold: [0.18, 0.35]
  asymmetry: [0.45, 0.8]   # C+/C-
  threshold_sigma: [0.01, 0.05]
  refractory_us: [800, 2000]
  shot_noise_hz: [0.05, 0.2]
  leak_hz: [0.02, 0.08]
  hot_pixel_fraction: [2.0e-4, 8.0e-4]
  hot_pixel_rate_hz: [60.0, 150.0]
  cutoff_hz: [100.0, 1000.0]
  flicker_probability: 0.5  # then depth uniform in flicker_depth
  flicker_hz: [100.0]
  flicker_depth: [0.05, 0.2]
