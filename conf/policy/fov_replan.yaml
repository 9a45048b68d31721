# Batched local replanner inside the field of view: heads for the furthest visible guidance cell around
# the visible moving obstacles, stepping only onto cells no visible obstacle can enter (hybridnav/experts.py).
name: fov_replan
