# Root config of eval.py (`python eval.py policy=astar_replan map=movingai map.path=...`).
# The env groups mirror conf/config.yaml; for policy=ppo/dqn the env config stored in the checkpoint
# is used instead, except for the groups and keys given on the command line.
defaults:
  # The schema, hybridnav/config.py::EvalConfig (as in conf/config.yaml).
  - optional schema@_global_: eval
  - map: random
  - env: dynamic
  - guidance: "on"
  - reward: paper
  - fov: paper
  - policy: astar
  - _self_

# Trained model for policy=ppo / policy=dqn: a file written by train.py, or the name of a shipped model
# (hybrid is models/hybrid.pt; an unknown name lists the available ones).
checkpoint: null

eval:
  # Episodes, one never-seen world each; the same worlds for every policy given eval.seed.
  episodes: 500
  # Seed of the evaluation worlds; keep it apart from training seeds.
  seed: 12345
  # Envs stepped together (capped at the episode count).
  num_envs: 32
  # Worlds generated at once; more episodes run in several pools seeded seed, seed + 1, ...
  pool_size: 500
  # Write a GIF and a final-frame PNG of the first `render` episodes (0 = none).
  render: 0
  # GIF frames per second.
  fps: 8.0
  # Past cells of each moving obstacle drawn as a fading trail.
  trail: 3
  # Longer episodes are subsampled to this many GIF frames.
  max_frames: 300
  # Pixels per cell in pictures; null fits the map into about 560 px.
  cell_px: null
  # tqdm progress bar.
  progress: true
  # Torch device of the env and the policy.
  device: cpu
  # Actions of a learned policy: greedy (the argmax, deterministic) or sample (drawn from the PPO
  # actor's distribution; torch's RNG is seeded from eval.seed). Classical policies: greedy only.
  actions: greedy

# The env seed is the evaluation seed (the worlds of pool c are seeded eval.seed + c).
seed: ${eval.seed}

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}_${policy.name}
  sweep:
    dir: multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${policy.name}
