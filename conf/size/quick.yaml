# CPU demo size (make demo): many very short clips, each a new pose drawn from the continuous pose prior
# around the action library (synth/motion/prior.py), with the scene variety of real recordings on (single
# hands, hand-free clips, views, distances; no slow motion or pauses: a 10 ms clip would stand still).
# A 10 ms clip (1-2 count windows of 2,048 events) costs about as much CPU as its fixed set-up, so the number
# of clips, not their length, buys poses. Measured against the previous quick size (256 x 30 ms, variety off),
# same machine, back to back (docs/benchmarks.md, "Distinct poses per CPU minute").
# Narrower mixes: size.variety.view_probability=0 size.variety.hand_free_probability=0 ... or
# variety.enabled=false (which also turns the pose prior off: the 8 actions only).
name: quick
sequences_per_shard: 128
variety:
  slow_probability: 0.0
  pause_probability: 0.0
  prior_probability: 1.0
  prior:
    speed: [1.0, 2.0]
splits:
  train: {num_sequences: 1152, num_subjects: 192, duration_s: 0.06, min_events: 2048}
  val: {num_sequences: 32, num_subjects: 8, duration_s: 0.03, action_offset: 3}
  test: {num_sequences: 64, num_subjects: 16, duration_s: 0.03, action_offset: 0}
