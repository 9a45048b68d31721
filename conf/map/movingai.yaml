# A fixed real map in MovingAI octile format; start/goal/obstacles are drawn per world.
kind: movingai
path: ???
height: null
width: null
static_density: null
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
