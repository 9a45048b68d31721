# A recurrent policy (hybridnav/models/recurrent.py): the MLP's (or, with encoder=cnn, the CNN's) layers ->
# ReLU -> a TorchRL GRUModule (cell=lstm: LSTMModule) -> linear actor and critic heads. PPO only, no
# imitation warm start. Every value is the schema's default: hybridnav/config.py::RecurrentSettings.
defaults:
  - /schema/model@_here_: gru
  - _self_
