# @package _global_
# The learned planner on the goal's distance field: hybrid_layouts' recipe (the map-family mixture, MLP 256,
# static mask, 6 DAgger rounds) with the guidance channel showing the static goal distance field
# (guidance.field, re-anchored reward) and the field_replan teacher, which reads only what that channel and
# the view show; then 1M frames of PPO.
# `python train.py +experiment=hybrid_field`.
defaults:
  - hybrid_layouts
experiment: hybrid_field
guidance:
  replan: true
  field: true
train:
  imitation: field_replan
  total_frames: 1000000
  eval_every: 250000
