# CPU demo size (make demo): many very short clips, each a new pose drawn from the continuous pose prior
# around the action library (synth/motion/prior.py), with the scene variety of real recordings on (single
# hands, hand-free clips so that presence learns "no hand", forearms, views, distances; no slow motion or
# pauses: a 12 ms clip would stand still). A training clip stops as soon as it holds one 2,048-event window
# (min_events; median 11.6 ms), so the CPU time buys poses, not more windows of one pose.
# Measured side by side with the previous quick size (256 x 30 ms, variety off; docs/benchmarks.md, "Distinct
# poses per CPU minute"): a clip costs 0.54x an old one and holds 1.67 distinct hand poses (20 mm) against
# 0.7: projected 10.8x the distinct poses (178 -> ~1,930 at 20 mm; 4.5x at 10 mm) for ~1.96x the time.
# The quickstart trains on the narrower size=demo (conf/size/demo.yaml: why); pretrain_cpu trains on this mix.
# Narrower mixes: size.variety.view_probability=0 size.variety.hand_free_probability=0 ... or
# variety.enabled=false (which also turns the pose prior off: the 8 actions only).
name: quick
sequences_per_shard: 288   # 6 shards (4 train, val, test): make demo runs shard=range(0,6)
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
