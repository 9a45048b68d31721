# Classical peer: replan A* every step with the moving obstacles in the field of view as blocked;
# idle while no path exists.
name: astar_replan
