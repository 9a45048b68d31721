# @package _global_
# models/hybrid.pt: the learned planner for real layouts. Imitation of the privileged goal_replan teacher
# on the map-family mixture (DAgger rounds of 200k states), then PPO on the mixture; the guidance shown
# re-anchored at the robot (what the teacher heads along), the MLP with a 256-wide hidden layer and the
# static action mask. `python train.py +experiment=hybrid`.
experiment: hybrid
seed: 1
map:
  kind: mix
env:
  dynamic_density: 0.005
  action_mask: static
guidance:
  replan: true
fov:
  moving_value: 2.0
model:
  hidden: 256
algo:
  lr: 1.0e-4
  anneal_lr: true
train:
  imitation: goal_replan
  total_frames: 1000000
imitation:
  rounds: 4
  epochs: 3
