# Privileged local replanner: the field-of-view search of fov_replan, but towards the window cell closest
# to the goal on the whole static map (it reads the static goal distances, which the observation does not
# show); the imitation teacher train.imitation=goal_replan (hybridnav/experts.py).
name: goal_replan
