# python train.py -m hydra/launcher=slurm experiment=E1,...,E8 seed=42,142,242,342,442
# Needs the launchers extra (pip install -e ".[launchers]"). Adjust partition/time to your cluster.
defaults:
  - submitit_slurm
timeout_min: 720
cpus_per_task: 4
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 16
nodes: 1
partition: null
array_parallelism: 40
