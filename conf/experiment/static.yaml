# @package _global_
# models/static.pt: Table I, first row (only static obstacles), paper-faithful.
defaults:
  - override /env: static
experiment: static
seed: 1
algo:
  anneal_lr: true
train:
  total_frames: 3000000
  num_threads: 1
