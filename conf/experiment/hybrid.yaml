# @package _global_
# models/hybrid.pt: the learned planner for real layouts. hybrid_layouts' recipe (the map-family mixture,
# the static mask) with the guidance channel showing the static goal distance field (guidance.field,
# re-anchored reward), cloned from the field_replan teacher, which reads only what that channel and the
# view show: an MLP 512 wide, 12 DAgger rounds of 200k states, after each 4 passes of 600k states drawn
# from all gathered so far, the rate annealed along a cosine within each round's fit. The one PPO batch
# that follows trains only the critic (imitation.critic_warmup_batches): PPO on the re-anchored reward
# lowered the in-training eval of every field warm start it continued. `python train.py +experiment=hybrid`.
defaults:
  - hybrid_layouts
experiment: hybrid
guidance:
  replan: true
  field: true
model:
  hidden: 512
imitation:
  rounds: 12
  epochs: 4
  fit_states: 600000
  lr_schedule: cosine
train:
  imitation: field_replan
  total_frames: 8192
  eval_every: 250000
  num_threads: null  # every core (hybrid_layouts pins one): the imitation fits are most of the run
