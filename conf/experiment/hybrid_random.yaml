# @package _global_
# models/hybrid_random.pt: the learned hybrid planner on random maps alone. Imitation of the fov_replan
# expert (6 DAgger rounds of 200k states), then 1M frames of PPO (Adam 1e-4, annealed); the MLP with a
# 256-wide hidden layer and the static action mask. `python train.py +experiment=hybrid_random`.
experiment: hybrid_random
seed: 1
env:
  action_mask: static
model:
  hidden: 256
algo:
  lr: 1.0e-4
train:
  imitation: fov_replan
  total_frames: 1000000
  eval_every: 250000
  num_threads: 1
imitation:
  rounds: 6
  epochs: 3
