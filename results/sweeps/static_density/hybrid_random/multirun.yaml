hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}_${policy.name}
  sweep:
    dir: results/sweeps/static_density/hybrid_random
    subdir: ${hybridnav_sweep_dirname:${hydra:job.num}}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.sweep.dir=results/sweeps/static_density/hybrid_random
    - hydra.mode=MULTIRUN
    task:
    - policy=ppo
    - checkpoint=models/hybrid_random.pt
    - map=random
    - map.static_density=0.1,0.2,0.3
    - env.dynamic_density=0.01
    - eval.episodes=100
    - eval.pool_size=100
    - eval.progress=false
  job:
    name: eval
    chdir: null
    override_dirname: checkpoint=models/hybrid_random.pt,env.dynamic_density=0.01,eval.episodes=100,eval.pool_size=100,eval.progress=false,map.static_density=0.1,0.2,0.3,map=random,policy=ppo
    id: ???
    num: ???
    config_name: eval
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/wt/layouts
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/wt/layouts/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      policy: ppo
      fov: paper
      reward: paper
      guidance: 'on'
      env: dynamic
      map: random
      schema@_global_: eval
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
map:
  kind: random
  height: 50
  width: 50
  static_density: 0.2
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
  path: null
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
reward:
  r1: -1.0
  r2: 10.0
  r3: 4.0
  r_collision: -100.0
  r_terminal: 100.0
fov:
  size: 15
  stack: 3
  moving_value: -1.0
policy:
  name: ppo
checkpoint: models/hybrid_random.pt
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
seed: ${eval.seed}
