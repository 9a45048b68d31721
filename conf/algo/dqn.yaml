# The paper's training text read as DQN (section IV.B): epsilon-greedy 1 -> 0.1 linearly over the
# first 500,000 steps, RMSprop at 3e-5; TorchRL DQNLoss with double DQN and a hard-copied target net.
# Every value is the schema's default: hybridnav/config.py::DQNSettings documents each key.
defaults:
  - /schema/algo@_here_: dqn
  - _self_
