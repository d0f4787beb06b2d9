# The data path on its own (the training config composes the same groups):
#   python -m ev2hands.data data=synthetic representation=lnes data.root=DIR
# It only reads: no Hydra output folder, no log file (logging goes to stdout).
defaults:
  - data: synthetic
  - representation: ec
  - augment: none
  - override hydra/job_logging: stdout
  - _self_

seed: 0
num_batches: 2
# null: the data config's own checks (synthetic: data.verify, default quick) and only num_batches batches
# read; full: scan every value of every split first (x/y within the sensor, t >= 0 and sorted, p, labels,
# GT; synthetic also sha256) — the output says what was checked, any error exits 1; none: indexing only.
verify: null

hydra:
  output_subdir: null
  job:
    chdir: false
  run:
    dir: .
