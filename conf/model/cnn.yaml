# A small convolutional encoder (hybridnav/models/cnn.py): 3x3 convolutions, then flatten ->
# Linear(hidden) -> ReLU -> Linear(5). Every value is the schema's default: hybridnav/config.py::CNNSettings.
defaults:
  - /schema/model@_here_: cnn
  - _self_
