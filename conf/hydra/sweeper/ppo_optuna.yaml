# @package hydra.sweeper
# Optuna's TPE search over PPO's step size, entropy bonus and discount, maximising the score train.py
# returns: the run's best eval/success_rate (docs/sweeps.md). Needs pip install -e ".[sweep]".
#   python train.py -m hydra/sweeper=ppo_optuna train.total_frames=1000000 hydra.sweeper.n_trials=30
# Every field of Hydra's optuna sweeper can be overridden (hydra.sweeper.n_jobs=2 with
# hydra/launcher=joblib runs two trials at a time; hydra.sweeper.storage=sqlite:///ppo.db keeps the study).
defaults:
  - optuna

direction: maximize
study_name: ppo
storage: null
n_trials: 20
n_jobs: 1  # trials per batch handed to the launcher
sampler:
  seed: 0  # the same trials for the same results
params:
  algo.lr: tag(log, interval(1.0e-5, 1.0e-3))
  algo.entropy_coef: tag(log, interval(1.0e-4, 5.0e-2))
  algo.gamma: interval(0.95, 0.999)
