# @package _global_
# models/hybrid_shielded.pt: hybrid's recipe with the shield action mask (moves onto or next to a visible
# moving obstacle are masked). `python train.py +experiment=hybrid_shielded`.
defaults:
  - hybrid
experiment: hybrid_shielded
env:
  action_mask: shield
imitation:
  rounds: 8
