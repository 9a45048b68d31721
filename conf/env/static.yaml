# Only static obstacles (the paper's static environment); the rest as env=dynamic
# (hybridnav/config.py::EnvSettings).
name: static
dynamic_density: 0.0
