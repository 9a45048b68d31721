# Eq. 1 of the paper, section IV.A defaults.
r1: -1.0
r2: 10.0
r3: 4.0
r_collision: -100.0
r_terminal: 100.0
