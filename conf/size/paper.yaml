# About the size of Ev2Hands-S (≈3.1e8 events); see docs/generate.md for the projected wall time.
name: paper
sequences_per_shard: 8
splits:
  train: {num_sequences: 1600, num_subjects: 200, duration_s: 5.0}
  val: {num_sequences: 160, num_subjects: 20, duration_s: 5.0, action_offset: 3}
  test: {num_sequences: 240, num_subjects: 30, duration_s: 5.0, action_offset: 5}
