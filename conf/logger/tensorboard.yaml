# TensorBoard event files written straight into the run directory (one run per Hydra job), through
# torchrl.record.loggers.TensorboardLogger: scalars, the config as text, eval episode images, and the
# hyperparameters with the final eval success (HPARAMS tab; in <run>/hparams).
defaults:
  - optional /schema/logger@_here_: tensorboard  # hybridnav/config.py::TensorboardSettings
  - _self_

name: tensorboard
flush_secs: 30
