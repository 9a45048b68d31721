# @package _global_
# models/hybrid_shielded.pt: hybrid's recipe with the shield action mask (moves onto or next to a visible
# moving obstacle are masked), with eight DAgger rounds: twelve did not raise the shielded model on the
# in-training eval or the validation families. Each fit passes over all the states gathered so far at a
# constant rate: with the shield, hybrid's capped, cosine-annealed fit did not raise the validation families.
# `python train.py +experiment=hybrid_shielded`.
defaults:
  - hybrid
experiment: hybrid_shielded
env:
  action_mask: shield
imitation:
  rounds: 8
  fit_states: null
  lr_schedule: constant
