# PPO with the paper's optimizer and step size (section IV.B: RMSprop, learning rate 3e-5) and raw
# Eq. 1 rewards; the rest follows stable-baselines' PPO defaults (the paper's reference [8]:
# no entropy bonus, GAE 0.95, clip 0.2), with our batch shape so runs stay comparable.
defaults:
  - optional /schema/algo@_here_: ppo  # hybridnav/config.py::PPOSettings
  - _self_

name: ppo_paper
optimizer: rmsprop
lr: 3.0e-5
gamma: 0.99
gae_lambda: 0.95
clip_epsilon: 0.2
epochs: 4
minibatch_size: 1024
entropy_coef: 0.0
critic_coef: 0.5
critic_loss: l2
normalize_advantage: true
max_grad_norm: 0.5
reward_scale: 1.0
# Linear learning-rate decay to 0 over train.total_frames; orthogonal initialisation of both nets.
anneal_lr: false
ortho_init: false
