# @package _global_
# The CPU ablation study (docs/results_cpu.md): one schedule for every Table 3 preset, at most 8 minutes
# of the 2 cores per run (validation and test included), so that 7 presets x 3 seeds fit in ~2.5-3 hours:
#   python -m ev2hands.generate size=demo output_dir=data/synthetic/demo
#   OMP_NUM_THREADS=1 python -m ev2hands -m seed=0,1,2 '+experiment=glob(ablation_*)' scale=cpu_study \
#     hydra/launcher=joblib hydra.launcher.n_jobs=2 hydra.sweep.dir=DIR    # two runs side by side
#   python -m ev2hands.report DIR
# The quickstart's recipe that learns on a CPU (docs/training.md, "The CPU demo"): the demo set (size=demo,
# the narrow mix: on the wide size=quick mix the quickstart network stood at test R-AUC 0.457 against the
# mean pose's 0.441 after 12 minutes, too close to the mean for the rows to differ), no augmentation (with it
# val R-AUC 0.226 against the mean pose's 0.409 after 600 steps), windows of 2,048 consecutive events, 1,024
# points, 400 validation windows, the joint terms lead and the MANO parameter terms are off; 1,000 steps.
# The presets set only the switches (representation, attention, seg, ial; ablation_switches the switches
# beyond the paper) and the name, so every key here holds for every row: this group is applied before
# `+experiment=`, and a preset that set one of these keys would win over it (check with --cfg job).
# Timing: two runs side by side on one thread each (hydra/launcher=joblib, n_jobs=2, OMP_NUM_THREADS=1)
# do more work per hour than one run on 2 threads (1.2 steps/s each against 1.66 for one, 2-core AMD EPYC);
# each run gets ~14-16 minutes of wall time for 7-8 minutes of the 2 cores, and max_time guards that.
data:
  root: ${paths.data_dir}/synthetic/demo
  batch_size: 16
  window: count
  count: 2048
  count_stride: 512
  max_val_windows: 400
representation:
  num_points: 1024
augment:   # = conf/augment/none.yaml
  noise_fraction: 0.0
  position_jitter_px: 0
  time_jitter_us: 0
  polarity_swap_prob: 0.0
  dropout_prob: 0.0
  window_scale_range: null
  rotate_deg: 0
  tilt_deg: 0
  mirror_prob: 0
loss:
  weights:
    joints: 0.03
    joints_rel: 0.5
    mano_orient: 0.0
    mano_pose: 0.0
    mano_shape: 0.0
    mano_transl: 0.0
trainer:
  max_steps: 1000
  max_time: "00:00:16:00"   # a guard (side by side, one thread each): stop, then test the best validation checkpoint
  val_check_interval: 250
  limit_val_batches: 1.0
