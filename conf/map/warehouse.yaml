# A new warehouse per world (MovingAI warehouse-*): rows of `map.layout.shelf_length` x `shelf_depth` shelf
# blocks separated by `aisle`-wide aisles inside a free `margin`. Every other value is the schema's
# default: hybridnav/config.py::MapSettings and LayoutSettings.
kind: warehouse
static_density: 0.0
