# SLURM array of shard jobs (needs the optional extra: pip install "ev2hands[slurm]"):
#   python -m ev2hands.generate -m size=paper 'shard=range(0,25)' hydra/launcher=generate_slurm output_dir=DIR
defaults:
  - submitit_slurm

timeout_min: 720
cpus_per_task: 1
mem_gb: 8
tasks_per_node: 1
nodes: 1
array_parallelism: 64
partition: null
