# SLURM cluster: python train.py -m hydra/launcher=slurm trainer=gpu model=...
# Needs the `sweep` extra. Edit partition/account for your cluster.
defaults:
  - submitit_slurm
timeout_min: 240
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
partition: null
array_parallelism: 32
