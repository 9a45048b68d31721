# TensorBoard event files written straight into the run directory (one run per Hydra job).
name: tensorboard
flush_secs: 30
