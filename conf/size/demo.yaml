# The make-demo size (+experiment=quickstart): the narrow mix the 12-minute CPU demo learns from. 256 clips
# of 30 ms (a clip holds one pose), frontal views at the calibrated distance, both hands, the 8 procedural
# actions (variety: false, so no pose prior): ~1-2 min on 2 cores.
# Why not size=quick (the training distribution of issue 16: pose prior, scene variety, hand-free clips):
# the quickstart on it stood at val R-AUC 0.389 / 0.395 / 0.338 after 300 / 600 / 900 steps against the
# mean pose's 0.409, and its best checkpoint tested at R-AUC 0.457 vs 0.441, RR-AUC 0.310 vs 0.309, seg
# mIoU 0.25 (fresh-clone make demo at 0bd3495, 20.0 min, 2-core AMD EPYC), while on this mix it beats the
# mean pose by more (docs/training.md, "The CPU demo"). Learning the wide mix in CPU
# minutes is the open part of issue 16.
name: demo
sequences_per_shard: 64
variety: false
splits:
  train: {num_sequences: 256, num_subjects: 64, duration_s: 0.03}
  val: {num_sequences: 32, num_subjects: 8, duration_s: 0.03, action_offset: 3}
  test: {num_sequences: 64, num_subjects: 16, duration_s: 0.03, action_offset: 0}
