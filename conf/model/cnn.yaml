# A small convolutional encoder (hybridnav/models/cnn.py): one 3x3 convolution (padding 1, then ReLU) per
# entry of channels, with the stride of the same entry of strides, then flatten -> Linear(hidden) -> ReLU
# -> Linear(5). Defaults: 6 -> 16 channels at stride 2 (15x15 -> 8x8), 16 -> 32 at 8x8, 2048 -> 128 -> 5.
# The PPO critic and the DQN Q-network use the same shape (1 and 5 outputs).
defaults:
  - optional /schema/model@_here_: cnn  # hybridnav/config.py::CNNSchema
  - _self_

name: cnn
channels: [16, 32]
strides: [2, 1]
hidden: 128
