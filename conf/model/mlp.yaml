# The paper's encoder (section IV.A): flatten 2*N_t*H_l*W_l -> Linear(hidden) -> ReLU -> Linear(5).
# Every value is the schema's default: hybridnav/config.py::MLPSettings.
defaults:
  - /schema/model@_here_: mlp
  - _self_
