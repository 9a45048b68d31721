# A fresh random map per world: H x W cells, a fraction `static_density` of them blocked.
kind: random
height: 50
width: 50
static_density: 0.2
path: null
# Worlds (map + start/goal + A* guidance + obstacle routes) are generated in bulk, ahead of
# time, into a pool of `pool_size`; each is used for `pool_reuse` episodes, then the pool is
# regenerated. pool_reuse: 1 gives every episode a never-seen world.
pool_size: 1024
pool_reuse: 1
# Generate the next pool in a background thread while this one is played.
prefetch: true
