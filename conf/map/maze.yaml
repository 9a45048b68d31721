# A new perfect maze per world (MovingAI maze-*-*-W): corridors `map.layout.corridor` wide between
# 1-cell walls, on an H x W canvas. `static_density` adds clutter (blocked cells) on top.
kind: maze
height: 50
width: 50
static_density: 0.0
layout:
  corridor: 2
