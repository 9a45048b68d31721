# Moving obstacles: round(dynamic_density * H * W) robots walking their own A* routes, a collision ends
# the episode, the step limit is H * W, no action mask. Every value is the schema's default:
# hybridnav/config.py::EnvSettings documents each key.
