# @package _global_
# models/hybrid_random_shielded.pt: the learned planner on random maps alone with the shield action mask
# (moves next to a visible moving obstacle are masked), warm-started by imitation of fov_replan.
# `python train.py +experiment=hybrid_random_shielded`.
experiment: hybrid_random_shielded
seed: 1
env:
  action_mask: shield
train:
  imitation: fov_replan
  total_frames: 1000000
  eval_every: 250000
  num_threads: 1
