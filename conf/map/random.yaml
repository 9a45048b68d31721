# A fresh random map per world: H x W cells, a fraction `static_density` of them blocked. Worlds (map +
# start/goal + A* guidance + obstacle routes) are generated in bulk, ahead of time, into a pool of
# `pool_size`; each is used for `pool_reuse` episodes, then the pool is regenerated (pool_reuse 1: every
# episode gets a never-seen world). Every value is the schema's default: hybridnav/config.py::MapSettings.
