# The paper's encoder (section IV.A): flatten 2*N_t*H_l*W_l -> Linear(hidden) -> ReLU -> Linear(5).
# The PPO critic and the DQN Q-network use the same shape (1 and 5 outputs).
defaults:
  - optional /schema/model@_here_: mlp  # hybridnav/config.py::MLPSchema
  - _self_

name: mlp
hidden: 128
