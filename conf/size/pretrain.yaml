# The shipped model's training set (issue 17, +experiment=pretrain_cpu, docs/pretrained.md): size=quick's
# mix (pose prior, single hands, hand-free clips, forearms, views and distances) with 4x the training clips,
# 4,608 in 16 shards and 768 subjects; everything else (clip length, min_events, val, test) as quick.
# ~13 min on 2 cores (18 shard jobs, hydra.launcher.n_jobs=2).
# Why 4x: on quick's 1,152 clips (~2,600 windows, 23 epochs by step 3,700) the training error fell while val
# R-AUC stood still (0.446 at step 4,000, 0.447 at 5,000): the network had learned the clips, not hands.
defaults:
  - quick
  - _self_
name: pretrain
splits:
  train: {num_sequences: 4608, num_subjects: 768}
