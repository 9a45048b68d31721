# Global A* guidance: observe = show the path segment P_l in the FOV; reward = pay r2 / r3 terms.
# replan = true re-anchors it at the robot every step: the shortest static path from the robot's cell
# (descent on the goal's distance field) is shown, and r2 pays each new minimum distance to the goal.
name: "on"
observe: true
reward: true
replan: false
