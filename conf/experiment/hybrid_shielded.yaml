# @package _global_
# models/hybrid_shielded.pt: the learned planner with the shield action mask (moves next to a visible
# moving obstacle are masked), warm-started by imitation of fov_replan.
experiment: hybrid_shielded
seed: 1
fov:
  moving_value: 2.0
env:
  action_mask: shield
algo:
  anneal_lr: true
train:
  imitation: fov_replan
  total_frames: 1000000
