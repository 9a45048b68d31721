# A Weights & Biases run through torchrl.record.loggers.WandbLogger (pip install wandb; log in with
# `wandb login`, or use mode: offline and `wandb sync` later). Scalars, the config, eval episode images;
# the run is named after the run directory and keeps its files in <run>/wandb.
# Every value is the schema's default: hybridnav/config.py::WandbSettings.
defaults:
  - /schema/logger@_here_: wandb
  - _self_
