# Batched reactive rule on the latest observation frame: step onto the adjacent guidance cell ahead
# unless a moving obstacle is on it or next to it, else idle (hybridnav/experts.py).
name: reactive
