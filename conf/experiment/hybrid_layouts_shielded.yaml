# @package _global_
# models/hybrid_layouts_shielded.pt: hybrid_layouts' recipe (imitation of fov_replan on the map-family
# mixture, then 2M frames of PPO on it) with the shield action mask (moves onto or next to a visible moving
# obstacle are masked). `python train.py +experiment=hybrid_layouts_shielded`.
defaults:
  - hybrid_layouts
experiment: hybrid_layouts_shielded
env:
  action_mask: shield
