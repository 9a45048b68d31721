# PPO, our tuned default (see docs/training.md "Why these defaults"): Adam 3e-4, rewards scaled by 0.01
# for the loss, entropy bonus 0.01, 4 epochs of 1024-frame minibatches per batch.
defaults:
  - optional /schema/algo@_here_: ppo  # hybridnav/config.py::PPOSettings
  - _self_

name: ppo
optimizer: adam
lr: 3.0e-4
gamma: 0.99
gae_lambda: 0.95
clip_epsilon: 0.2
epochs: 4
minibatch_size: 1024
entropy_coef: 0.01
critic_coef: 0.5
critic_loss: smooth_l1
normalize_advantage: true
max_grad_norm: 0.5
reward_scale: 0.01
# Linear learning-rate decay to 0 over train.total_frames; orthogonal initialisation of both nets.
anneal_lr: false
ortho_init: false
