# Test size: every action (train) and both hands, all three splits with disjoint subjects; ~1 min on 2 cores.
name: tiny
sequences_per_shard: 4
splits:
  train: {num_sequences: 8, num_subjects: 4, duration_s: 0.15}
  val: {num_sequences: 2, num_subjects: 1, duration_s: 0.1, action_offset: 4}
  test: {num_sequences: 2, num_subjects: 1, duration_s: 0.1, action_offset: 6}
