# Root config. Every group mirrors a module of the package (see README "Configuration").
defaults:
  # The schema, hybridnav/config.py::TrainConfig, registered when hybridnav.config is imported (train.py,
  # eval.py and every module that reads config import it): Hydra rejects unknown keys and wrong types, naming
  # the key. "optional": a Hydra compose that never imported it still composes, and run_settings() then
  # applies the same schema to the composed dict.
  - optional schema@_global_: config
  - map: random
  - env: dynamic
  - guidance: "on"
  - reward: paper
  - fov: paper
  - algo: ppo
  - model: mlp
  - logger: tensorboard
  - _self_

# One seed for everything random (maps, start/goal, obstacles, conflict draws, network init).
seed: 0

# Training loop (hybridnav/config.py::TrainSettings documents every field).
train:
  total_frames: 5000000  # env steps (the paper: 5M); rounded up to whole batches
  num_envs: 128  # envs in one batched env (per worker with collector=multi)
  frames_per_batch: 8192  # env steps between updates, all workers together
  device: cpu  # cpu, or cuda / cuda:N
  collector: single  # single (Collector) or multi (MultiSyncCollector, num_workers processes)
  num_workers: 2
  num_threads: null  # torch threads in the trainer; null = torch default
  precision: fp32  # fp32, or bf16: the networks' large products in bfloat16 (autocast), the rest float32
  eval_every: 500000  # frames between greedy evaluations on the fixed eval worlds (0: end only)
  eval_episodes: 256  # fixed eval worlds, seeded seed + eval_seed_offset (disjoint from training); +-6 points
  eval_seed_offset: 10000
  eval_image: true  # log one rendered eval episode per evaluation as eval/episode
  checkpoint_every: 500000  # frames between checkpoints/last.pt writes (0: end only)
  log_every: 100000  # frames between console lines when no progress bar is shown
  progress: auto  # auto (bar on a TTY, log lines otherwise), bar, lines
  resume: null  # checkpoint path to continue from, or auto: this run dir's checkpoints/last.pt if any
  imitation: null  # expert for a warm start before PPO: null (PPO from scratch), reactive, fov_replan

# Imitation warm start (used when train.imitation names an expert; hybridnav/training/imitation.py;
# fields: hybridnav/config.py::ImitationSettings).
imitation:
  rounds: 4  # round 0: the expert drives; later rounds: the learner drives, the expert labels (DAgger)
  frames_per_round: 200000  # labelled states per round
  epochs: 2  # passes over all data gathered so far, after each round
  minibatch_size: 1024
  lr: 1.0e-3  # Adam, cross-entropy on the expert's actions
  num_envs: 256  # envs stepped together while collecting
  critic_warmup_batches: 4  # first PPO batches train only the critic, so the cloned actor is kept
  dynamic_density: null  # moving-obstacle density of the imitation worlds (null: env.dynamic_density)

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
