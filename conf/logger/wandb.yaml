# A Weights & Biases run through torchrl.record.loggers.WandbLogger (pip install wandb; log in with
# `wandb login`, or use mode: offline and `wandb sync` later). Scalars, the config, eval episode images;
# the run is named after the run directory and keeps its files in <run>/wandb.
defaults:
  - optional /schema/logger@_here_: wandb  # hybridnav/config.py::WandbSettings
  - _self_

name: wandb
project: hybridnav
entity: null  # team or user; null: your default entity
group: null  # e.g. one group per sweep
mode: online  # online, offline or disabled
