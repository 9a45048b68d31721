# A new perfect maze per world (MovingAI maze-*-*-W): corridors `map.layout.corridor` wide between 1-cell
# walls on the H x W canvas; `static_density` adds clutter on top. Every other value is the schema's
# default: hybridnav/config.py::MapSettings and LayoutSettings.
kind: maze
static_density: 0.0
