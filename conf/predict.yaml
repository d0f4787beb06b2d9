# python -m ev2hands.predict input=<recording> output_dir=<dir> [ckpt_path=<ckpt>] [camera=davis240]
#   [input.flip_y=true]  (a file whose y origin is the bottom row; input=FILE then reads as input.path=FILE)
# Tracks both hands at every window step (default 2 ms windows every 1 ms, Ev2Hands-R rule); see
# docs/tracking.md.
defaults:
  - camera: from_file
  - _self_

input:                   # the recording: input=FILE, or input.path=FILE with the reader settings below
  path: ???
  flip_y: false           # true: the file's y origin is the bottom row (jAER / EDAT24 DAVIS240C: row = 179 - y)
ckpt_path: null           # null: the shipped pretrained model (ev2hands.pretrained_checkpoint(), docs/pretrained.md)
output_dir: predict_output
device: cpu
threads: null             # torch CPU threads (null: torch's default); 1 is much faster on a busy machine
seed: 0
progress: true
tta: none                 # none | mirror: also run each window's horizontal mirror and average (~2x network time)

window:
  window_us: 2000          # window length, µs
  stride_us: 1000          # one output row per stride (1 kHz)
  min_events: 2048         # extend a window backwards to at least this many events (null: off)
  min_valid_events: 256    # fewer events in the (extended) window -> "no data" (valid = false)
  max_span_us: 100000      # an extended window reaching back further than this -> "no data"
  max_event_age_us: 10000  # no event in the last 10 ms before the window's end -> "no data" (a gap)
  batch_size: 64           # windows per network call
  gap_min_steps: 1000      # >= this many no-data steps in a row (whole batches) -> one no-data span in
                           # predictions.npz (gap_*), not rows; null: one row per step whatever the span

presence:                  # hysteresis on sigmoid(presence_logit), per hand
  # null: the checkpoint's per-hand calibration (python -m ev2hands.calibrate_presence, docs/tracking.md)
  # when it has one, else 0.6 / 0.4; a number sets both hands, [left, right] each
  on_threshold: null    # a hand turns on at p >= this
  off_threshold: null   # ... and off at p <= this

smoothing:
  method: one_euro         # one_euro | kalman | none
  min_cutoff_hz: 1.0       # 1€ cutoff at rest, Hz
  beta_m: 20.0             # 1€ speed coefficient for metres (joints, transl), Hz per m/s
  beta_unit: 0.5           # ... for unitless quantities (6D rotation, PCA pose, shape)
  d_cutoff_hz: 1.0         # derivative cutoff, Hz
  q_m: 1.0                 # Kalman white-acceleration density for metres, m^2/s^3
  r_m: 9.0e-06             # Kalman measurement variance for metres, m^2 (3 mm)^2
  q_unit: 20.0
  r_unit: 0.01

outputs:
  table: null              # csv | parquet (parquet needs pyarrow)
  dense_table: false       # true: the table has one row per step, no-data spans expanded (memory ~ time span)
  meshes: null             # ply | obj (one file per kept frame, meshes/) | glb (one file, meshes.glb)
  mesh_every: 10           # keep every n-th step's meshes
  video: video.gif         # file name in output_dir (.gif | .mp4 needs imageio-ffmpeg), null = none
  video_fps: 25
  playback_rate: 0.1       # recording seconds per video second (0.1 = 10x slow motion)
  max_video_frames: 300

read:
  chunk_events: 262144     # events per lazily read chunk
  options: {}              # reader options, e.g. {columns: xytp, time_unit: ns}

hydra:
  job:
    name: predict
    chdir: false
  run:
    dir: ${output_dir}/.hydra
  output_subdir: null
