# @package _global_
# models/no_guidance.pt: Table I, second row (dynamic environment without the global path).
defaults:
  - override /guidance: "off"
experiment: no_guidance
seed: 1
train:
  total_frames: 2000000
  num_threads: 1
