# Greedy actions of a PPO checkpoint (needs checkpoint=PATH or checkpoint=NAME of a shipped model).
name: ppo
