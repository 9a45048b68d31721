# @package _global_
# models/hybrid_layouts.pt: the learned planner for real layouts. Imitation of the fov_replan expert on the
# map-family mixture (6 DAgger rounds of 200k states), then 2M frames of PPO on the mixture; the MLP with a
# 256-wide hidden layer and the static action mask. `python train.py +experiment=hybrid_layouts`.
defaults:
  - override /map: mix
experiment: hybrid_layouts
seed: 1
env:
  dynamic_density: 0.005
  action_mask: static
model:
  hidden: 256
algo:
  lr: 1.0e-4
train:
  imitation: fov_replan
  total_frames: 2000000
  num_threads: 1
imitation:
  rounds: 6
  epochs: 3
