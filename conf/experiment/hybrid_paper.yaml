# @package _global_
# models/hybrid_paper.pt: the paper's hybrid method (Table I, last row), paper-faithful: MLP 128, PPO from
# scratch, 5M frames, no action mask, no re-anchoring, no imitation; moving obstacles shown as 2.0. Every
# value but the seed is the default, so a plain `python train.py` trains this recipe.
experiment: hybrid_paper
seed: 1
train:
  num_threads: 1
