# @package _global_
# The CPU ablation study (docs/results_cpu.md): one schedule for every Table 3 preset, at most 8 minutes
# of the 2 cores per run (validation and test included), so that 6 presets x 3 seeds fit in ~2.5 hours:
#   python -m ev2hands.generate size=quick output_dir=data/synthetic/quick
#   OMP_NUM_THREADS=1 python -m ev2hands -m '+experiment=glob(ablation_*)' seed=0,1,2 scale=cpu_study \
#     hydra/launcher=joblib hydra.launcher.n_jobs=2 hydra.sweep.dir=DIR    # two runs side by side
#   python -m ev2hands.report DIR
# The quickstart's recipe that learns on a CPU (docs/training.md, "The CPU demo"): the quick set, windows of
# 2,048 consecutive events, 1,024 points, 400 validation windows, the joint terms lead and the MANO
# parameter terms are off; fewer steps. The presets set only the switches (representation, attention, seg,
# ial) and the name, so every key here holds for every row: this group is applied before `+experiment=`,
# and a preset that set one of these keys would win over it (check with --cfg job).
# Timing: two runs side by side on one thread each (hydra/launcher=joblib, n_jobs=2, OMP_NUM_THREADS=1)
# do more work per hour than one run on 2 threads (docs/results_cpu.md); each run gets ~16 minutes of wall
# time for 8 minutes of the 2 cores, and max_time guards that. One at a time the same runs take longer in all.
data:
  root: ${paths.data_dir}/synthetic/quick
  batch_size: 16
  window: count
  count: 2048
  count_stride: 512
  max_val_windows: 400
representation:
  num_points: 1024
loss:
  weights:
    joints: 0.03
    joints_rel: 0.5
    mano_orient: 0.0
    mano_pose: 0.0
    mano_shape: 0.0
    mano_transl: 0.0
trainer:
  max_steps: 1500
  max_time: "00:00:15:30"   # a guard (side by side, one thread each): stop, then test the best validation checkpoint
  val_check_interval: 300
  limit_val_batches: 1.0
