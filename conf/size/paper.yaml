# About the size of Ev2Hands-S (≈3.1e8 events at ≈0.75 M events per simulated second; 400 s of motion).
# Projected wall time on 2 cores ≈ 0.6–0.7 h (docs/benchmarks.md). Run it sharded:
#   python -m ev2hands.generate -m size=paper 'shard=range(0,25)' hydra/launcher=joblib output_dir=DIR
#   python -m ev2hands.generate size=paper stage=manifest output_dir=DIR
# Scene variety on (conf/generate.yaml `variety`): hand-free (10 %) and single-hand (15 %) sequences, forearms,
# views and distances, and 75 % of the actions re-posed by the continuous pose prior.
name: paper
sequences_per_shard: 8
splits:
  train: {num_sequences: 160, num_subjects: 80, duration_s: 2.0}
  val: {num_sequences: 16, num_subjects: 8, duration_s: 2.0, action_offset: 3}
  test: {num_sequences: 24, num_subjects: 12, duration_s: 2.0, action_offset: 5}
