# @package _global_
# models/static.pt: Table I, first row (only static obstacles), paper-faithful. A static world shows no
# moving obstacle; fov.moving_value is the value models/static.pt records, so that evaluating it in a
# dynamic world reads moving obstacles as it was built to.
defaults:
  - override /env: static
experiment: static
seed: 1
fov:
  moving_value: -1.0
train:
  total_frames: 3000000
  num_threads: 1
