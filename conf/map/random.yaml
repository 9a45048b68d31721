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
# Draw the next pool's seed when this one arrives and prepare that pool ahead.
prefetch: true
# Generate the prefetched pool in a background thread while this one is played (true), or on
# `workers` threads when it is needed (false). On a CPU-only machine the thread competes with torch
# for the cores, so false is faster there (docs/benchmarks.md). The same worlds either way.
prefetch_thread: false
# Threads generating a pool: null = 1 in the background thread, else torch's intra-op thread count.
workers: null
