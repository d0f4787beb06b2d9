# CPU demo size: 24 sequences of 0.5 s (≈1e7 events), a few minutes on 2 cores.
name: quick
sequences_per_shard: 4
splits:
  train: {num_sequences: 16, num_subjects: 8, duration_s: 0.5}
  val: {num_sequences: 4, num_subjects: 2, duration_s: 0.5, action_offset: 2}
  test: {num_sequences: 4, num_subjects: 2, duration_s: 0.5, action_offset: 5}
