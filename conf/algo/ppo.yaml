# PPO with the tuned defaults (see docs/training.md "Why these defaults"): Adam 3e-4, rewards scaled by 0.01
# for the loss, entropy bonus 0.01, 4 epochs of 1024-frame minibatches per batch. Every value is the
# schema's default: hybridnav/config.py::PPOSettings documents each key.
defaults:
  - /schema/algo@_here_: ppo
  - _self_
