# Greedy actions of a DQN checkpoint (needs checkpoint=PATH).
name: dqn
