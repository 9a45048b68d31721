# @package _global_
# models/hybrid_paper.pt: the paper's hybrid method (Table I, last row), paper-faithful: MLP 128, PPO from
# scratch, 5M frames, no action mask, no re-anchoring, no imitation; moving obstacles shown as 2.0.
experiment: hybrid_paper
seed: 1
fov:
  moving_value: 2.0
algo:
  anneal_lr: true
train:
  total_frames: 5000000
  num_threads: 1
