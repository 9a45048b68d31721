# @package _global_
# hybrid_field's recipe with the shield action mask (moves onto or next to a visible moving obstacle are
# masked). `python train.py +experiment=hybrid_field_shielded`.
defaults:
  - hybrid_field
experiment: hybrid_field_shielded
env:
  action_mask: shield
