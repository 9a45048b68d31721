# A fixed real map in MovingAI octile format; start/goal/obstacles are drawn per world.
kind: movingai
path: ???
height: null
width: null
static_density: null
pool_size: 1024
pool_reuse: 1
# Generate the next pool in a background thread while this one is played.
prefetch: true
