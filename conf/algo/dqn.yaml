# The paper's training text read as DQN (section IV.B): epsilon-greedy 1 -> 0.1 linearly over the
# first 500,000 steps, RMSprop at 3e-5; TorchRL DQNLoss with double DQN and a hard-copied target net.
defaults:
  - optional /schema/algo@_here_: dqn  # hybridnav/config.py::DQNSettings
  - _self_

name: dqn
optimizer: rmsprop
lr: 3.0e-5
gamma: 0.99
eps_start: 1.0
eps_end: 0.1
eps_frames: 500000
buffer_size: 100000
batch_size: 256
updates_per_batch: 32
learning_starts: 10000
loss_function: smooth_l1
double_dqn: true
# hard: copy online -> target every target_update_interval gradient steps; soft: Polyak with tau.
target_update: hard
target_update_interval: 1000
tau: 0.005
max_grad_norm: 10.0
reward_scale: 0.01
