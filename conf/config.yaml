# Root config of train.py. Every group mirrors a module of the package (docs/configuration.md); every
# default is written once, in the schema hybridnav/config.py (TrainConfig and the settings it holds,
# registered with Hydra when hybridnav.config is imported: Hydra rejects unknown keys and wrong types,
# naming the key). The YAML files of each group set only what their option changes.
defaults:
  - schema@_global_: config
  - map: random
  - env: dynamic
  - guidance: "on"
  - reward: paper
  - fov: paper
  - algo: ppo
  - model: mlp
  - logger: tensorboard
  - _self_

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${algo.name}_${env.name}_guidance-${guidance.name}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # One readable dir per job, e.g. 0_env.dynamic_density=0.02,map.static_density=0.1 (long names
    # are cut and suffixed with a hash: hybridnav/training/sweep.py)
    subdir: ${hybridnav_job_dirname:${hydra:job.num},${hydra:job.override_dirname}}
  job:
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        exclude_keys:
          - train.resume
          - train.progress
          - hydra.launcher.n_jobs
