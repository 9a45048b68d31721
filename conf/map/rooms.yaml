# A new grid of rooms per world (MovingAI room-*-*-K): walls every `map.layout.room` cells with
# `map.layout.door`-wide doors (a spanning tree of doors, plus `map.layout.extra_doors` of the other wall
# segments). Every other value is the schema's default: hybridnav/config.py::MapSettings and LayoutSettings.
kind: rooms
static_density: 0.0
