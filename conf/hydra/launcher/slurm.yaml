# @package hydra.launcher
# Slurm array jobs through hydra-submitit-launcher (pip install -e ".[sweep]"), one training run per job:
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=<yours> map.static_density=0.1,0.2,0.3
# Every field of submitit_slurm can be overridden (hydra.launcher.account=..., gpus_per_node=1 with
# train.device=cuda). Slurm sends SIGTERM before killing a job; train.py then writes checkpoints/last.pt,
# so a job can be continued with train.resume=<job dir>/checkpoints/last.pt.
defaults:
  - submitit_slurm

timeout_min: 60  # the paper's 5M frames take ~15 min at 6k frames/s; leave headroom
nodes: 1
tasks_per_node: 1
cpus_per_task: 2
mem_gb: 8
partition: null
array_parallelism: 64
signal_delay_s: 120
