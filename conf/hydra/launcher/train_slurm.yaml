# SLURM jobs for training sweeps (needs the optional extra: pip install "ev2hands[slurm]"):
#   python -m ev2hands -m '+experiment=glob(ablation_*)' hydra/launcher=train_slurm scale=paper trainer=gpu
defaults:
  - submitit_slurm

timeout_min: 2880
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 64
nodes: 1
array_parallelism: 8
partition: null
