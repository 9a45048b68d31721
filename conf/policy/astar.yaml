# Follow the static A* guidance P_g; blind to moving obstacles.
name: astar
