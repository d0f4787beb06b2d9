# Synthetic two-hand event dataset (Ev2Hands-S recipe, done right).
#   python -m ev2hands.generate size=tiny|quick|paper output_dir=DIR seed=N
#   parallel shards:  python -m ev2hands.generate -m size=quick 'shard=range(0,6)' hydra/launcher=joblib output_dir=DIR
#                     python -m ev2hands.generate size=quick stage=manifest output_dir=DIR
# See docs/generate.md.
defaults:
  - size: tiny
  - motion: procedural
  # event sensor model: davis346 (calibrated DVS noise + per-sequence randomisation) | ideal (plain ESIM);
  # override single values with sensor.refractory_us=500, sensor.randomize={} (docs/event_simulator.md)
  - sensor: davis346
  - _self_

output_dir: data/synthetic/${size.name}
seed: 0
# null: every shard of the plan (then the manifest); an int: only that shard (no manifest).
shard: null
# all | shards (no manifest) | manifest (merge finished shards) | plan (print the shard list)
stage: all
# true: delete foreign/corrupt shards in output_dir and regenerate them
overwrite: false
progress: true
interhand_dir: null
# motion playback: 1.0 = real time; 0.03 ≈ the official 33x compression (30 fps poses stamped 1 ms apart)
time_scale: 1.0
compression: gzip
gt_rate_hz: 1000
sequence_gap_us: 100000

# Scene variety of real recordings, drawn per procedural sequence (docs/generate.md, synth/motion/variety.py).
# enabled: null = the size's `variety` (quick: off), else on, except with sensor=ideal (which then reproduces
# the earlier output byte for byte).
variety:
  enabled: null
  single_hand_probability: 0.15   # one hand (left/right 50/50) absent for the whole sequence
  view_probability: 0.35          # non-frontal viewpoint, angles uniform in the ranges (degrees)
  view_tilt_deg: [-20.0, 50.0]    # about the camera x axis; > 0: looking down, as from above a table
  view_yaw_deg: [-35.0, 35.0]
  view_roll_deg: [-20.0, 20.0]
  distance_scale: [0.9, 1.6]      # pair moved along the viewing ray (> 1: farther, smaller in the image)
  slow_probability: 0.3           # played at `speed` of the native speed
  speed: [0.3, 0.8]
  pause_probability: 0.25         # a smooth stop of `pause_s` seconds at a random time
  pause_s: [0.05, 0.3]
  hand_free_probability: 0.1      # no hand at all: background, distractors, flicker, noise (presence: "no hand")
  prior_probability: 0.75         # the action re-posed by the continuous pose prior (synth/motion/prior.py)
  prior:
    pca_std: 0.7                  # key-pose mixture + N(0, pca_std²) per PCA coefficient (|c| <= 2)
    articulation: [0.2, 0.6]      # finger motion amplitude (PCA units) ...
    articulation_hz: [1.0, 4.0]   # ... and frequencies
    wrist_rotation_deg: 40.0      # each hand turned about its wrist, angle uniform in [0, this]
    speed: [1.0, 1.0]             # every curve of the action played this many times faster

camera:
  preset: davis346   # davis346 | davis240 | custom
  width: null
  height: null
  vfov_deg: 30.0
  fx: null
  fy: null
  cx: null
  cy: null

hand_model:
  num_pca_comps: 6
  flat_hand_mean: false
  # folder with MANO_RIGHT.pkl / MANO_LEFT.pkl (or set EV2HANDS_MANO_DIR); null: env var or the stand-in
  model_path: null

scene:
  vertex_noise_std_m: 0.003
  forearm: true
  forearm_radius_m: 0.0275
  forearm_length_m: 0.35
  num_lights: 5
  light_drift: true
  specular: 0.04
  background_kinds: [noise, stripes, gradient, blobs]
  photo_dir: null
  photo_probability: 0.5
  distractors_max: 2
  distractor_probability: 0.6
  hand_free_distractor_speed_mps: 1.0   # a sequence without hands always has a distractor, this fast at most
  small_object_probability: 0.0   # a row of small swinging balls or thin rods, label 0 (synth/render/scene.py)
  small_object_speed_mps: 1.5

sampling:
  max_px: 0.5
  min_step_us: 10
  max_step_us: 5000
  max_log_brightness_step: 0.05
  chunk_us: 20000

hydra:
  job:
    name: generate
    chdir: false
  run:
    dir: ${output_dir}/.hydra/run-${now:%Y%m%d-%H%M%S}
  sweep:
    dir: ${output_dir}/.hydra/multirun-${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
