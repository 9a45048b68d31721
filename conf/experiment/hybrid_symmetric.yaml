# @package _global_
# models/hybrid_symmetric.pt: hybrid's recipe with the fit augmented by the grid's eight views
# (imitation.symmetry=dihedral): each minibatch is seen in one mirrored or turned view drawn at random,
# its observations, masks and expert actions turned alike, so the student learns every move in every
# orientation. Every move the expert rates best counts as its answer (imitation.ties=any): the expert's
# tie-break (the first best move in action order) does not turn with the grid.
# `python train.py +experiment=hybrid_symmetric`.
defaults:
  - hybrid
experiment: hybrid_symmetric
imitation:
  symmetry: dihedral
  ties: any
