# PPO with the paper's optimizer and step size (section IV.B: RMSprop, learning rate 3e-5) and raw
# Eq. 1 rewards; the rest follows stable-baselines' PPO defaults (the paper's reference [8]:
# no entropy bonus, GAE 0.95, clip 0.2), with the same batch shape as algo=ppo so runs stay comparable.
# Only what differs from algo=ppo is set here (hybridnav/config.py::PPOSettings).
defaults:
  - /schema/algo@_here_: ppo
  - _self_

name: ppo_paper
optimizer: rmsprop
lr: 3.0e-5
entropy_coef: 0.0
critic_loss: l2
reward_scale: 1.0
