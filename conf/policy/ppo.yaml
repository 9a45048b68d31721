# Greedy actions of a PPO checkpoint (needs checkpoint=PATH).
name: ppo
