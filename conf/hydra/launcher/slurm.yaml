# @package hydra.launcher
# Slurm array jobs through hydra-submitit-launcher (pip install -e ".[sweep]"), one training run per job:
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=<yours> train.resume=auto \
#       map.static_density=0.1,0.2,0.3
# Every field of submitit_slurm can be overridden (hydra.launcher.account=..., gpus_per_node=1 with
# train.device=cuda). Preemption-proof runs (docs/training.md, "Slurm: requeue on time-out"): Slurm sends
# SIGUSR2 signal_delay_s before the time limit; train.py finishes the batch, writes checkpoints/last.pt and
# hands the job to submitit, which requeues it (at most max_num_timeout times); the requeued job starts in
# the same job directory and continues from that last.pt with train.resume=auto.
defaults:
  - submitit_slurm

timeout_min: 60  # the paper's 5M frames take ~15 min at 6k frames/s; leave headroom
nodes: 1
tasks_per_node: 1
cpus_per_task: 2
mem_gb: 8
partition: null
array_parallelism: 64
signal_delay_s: 120  # SIGUSR2 this long before the limit: room for the current batch and the checkpoint
max_num_timeout: 20  # requeues after a time-out (submitit's default 0 ends the job at its first limit)
