# Root config. Every group mirrors a module of the package (see README "Configuration").
defaults:
  - map: random
  - env: dynamic
  - guidance: "on"
  - reward: paper
  - fov: paper
  - _self_

# One seed for everything random (maps, start/goal, obstacles, conflict draws).
seed: 0
