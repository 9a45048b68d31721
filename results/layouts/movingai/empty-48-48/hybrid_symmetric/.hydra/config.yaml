map:
  kind: movingai
  height: null
  width: null
  static_density: null
  size: null
  layout:
    corridor: 2
    room: 8
    door: 1
    extra_doors: 0.5
    shelf_length: 10
    shelf_depth: 2
    aisle: 1
    margin: 3
  mix:
    weights:
      random: 1.0
      maze: 1.0
      rooms: 1.0
      warehouse: 1.0
    densities: {}
  path: data/movingai/empty-48-48.map
  pool_size: 1024
  pool_reuse: 1
  prefetch: true
  prefetch_thread: false
  workers: null
env:
  name: dynamic
  dynamic_density: 0.01
  p_wait: 0.9
  collision_ends_episode: true
  max_steps: null
  action_mask: none
guidance:
  name: 'on'
  observe: true
  reward: true
  replan: false
  field: false
  field_goal: false
reward:
  r1: -1.0
  r2: 10.0
  r3: 4.0
  r_collision: -100.0
  r_terminal: 100.0
fov:
  size: 15
  stack: 3
  moving_value: 2.0
policy:
  name: ppo
checkpoint: models/hybrid_symmetric.pt
eval:
  episodes: 100
  seed: 12345
  num_envs: 32
  pool_size: 100
  render: 0
  fps: 8.0
  trail: 3
  max_frames: 300
  cell_px: null
  progress: false
  device: cpu
  actions: greedy
  escape_after: null
  escape_steps: 6
  escape_cycle: null
  symmetry: null
seed: ${eval.seed}
