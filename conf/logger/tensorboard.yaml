# TensorBoard event files written straight into the run directory (one run per Hydra job), through
# torchrl.record.loggers.TensorboardLogger: scalars, the config as text, eval episode images, and the
# hyperparameters with the final eval success (HPARAMS tab; in <run>/hparams).
# Every value is the schema's default: hybridnav/config.py::TensorboardSettings.
defaults:
  - /schema/logger@_here_: tensorboard
  - _self_
