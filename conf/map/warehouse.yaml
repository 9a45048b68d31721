# A new warehouse per world (MovingAI warehouse-*): rows of shelf blocks separated by aisles, inside a
# free margin.
kind: warehouse
height: 50
width: 50
static_density: 0.0
layout:
  shelf_length: 10
  shelf_depth: 2
  aisle: 1
  margin: 3
