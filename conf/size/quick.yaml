# CPU demo size (make demo): many short clips rather than a few long ones (a 30 ms clip holds one pose, and
# the demo network learns from the number of distinct poses), 10.6 s simulated, ~1 min on 2 cores.
# variety: false -- frontal views at the calibrated distance, both hands, native speed (issue-9 scene variety
# off): the demo must learn in ~12 CPU minutes. Turn it on with variety.enabled=true.
name: quick
sequences_per_shard: 64
variety: false
splits:
  train: {num_sequences: 256, num_subjects: 64, duration_s: 0.03}
  val: {num_sequences: 32, num_subjects: 8, duration_s: 0.03, action_offset: 3}
  test: {num_sequences: 64, num_subjects: 16, duration_s: 0.03, action_offset: 0}
