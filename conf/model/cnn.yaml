# A small convolutional encoder (hybridnav/models/cnn.py): one 3x3 conv per entry of channels (the second
# with stride 2: 15x15 -> 8x8), ReLU after each, then flatten -> Linear(hidden) -> ReLU -> Linear(5).
# The PPO critic and the DQN Q-network use the same shape (1 and 5 outputs).
name: cnn
channels: [16, 32]
hidden: 128
