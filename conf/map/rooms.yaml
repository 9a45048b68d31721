# A new grid of rooms per world (MovingAI room-*-*-K): walls every `map.layout.room` cells, doors
# `map.layout.door` wide (a spanning tree of doors, plus `extra_doors` of the other walls).
kind: rooms
height: 50
width: 50
static_density: 0.0
layout:
  room: 8
  door: 1
  extra_doors: 0.5
