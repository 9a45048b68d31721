# Moving obstacles: round(dynamic_density * H * W) robots walking their own A* routes.
name: dynamic
dynamic_density: 0.01
# Probability that a blocked obstacle waits (else it reverses along its route).
p_wait: 0.9
# true: a collision ends the episode as a failure; false: the robot stays put and is penalised.
collision_ends_episode: true
# Step limit (truncation). null = H * W, longer than any simple path, so an A* follower can
# always finish.
max_steps: null
# Action mask output "action_mask" (N, 5) bool, True = allowed, read by masked actors:
# none (the paper: no mask), static (moves into static cells or off the map are masked), shield (also
# moves into a cell a visible moving obstacle stands on or next to). Idle is never masked.
action_mask: none
