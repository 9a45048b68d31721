# Root config of eval.py (`python eval.py policy=astar_replan map=movingai map.path=...`).
# The env groups mirror conf/config.yaml; for policy=ppo/dqn the env config stored in the checkpoint
# is used instead, except for the groups and keys given on the command line. Every default is written
# once, in the schema hybridnav/config.py::EvalConfig (the eval node: EvalSettings).
defaults:
  - schema@_global_: eval
  - map: random
  - env: dynamic
  - guidance: "on"
  - reward: paper
  - fov: paper
  - policy: astar
  - _self_

# The env seed is the evaluation seed (the worlds of pool c are seeded eval.seed + c).
seed: ${eval.seed}

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}_${policy.name}
  sweep:
    dir: multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # One dir per job named by the keys the multirun varies only, e.g. 3_env.dynamic_density=0.03
    # for `policy=astar env.dynamic_density=0.005,...,0.05` (hybridnav/training/sweep.py)
    subdir: ${hybridnav_sweep_dirname:${hydra:job.num}}
