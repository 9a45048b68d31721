# Greedy actions of a DQN checkpoint (needs checkpoint=PATH or checkpoint=NAME of a shipped model).
name: dqn
