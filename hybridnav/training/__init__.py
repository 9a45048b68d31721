"""Training: validated settings, PPO / DQN from TorchRL parts, the loop, logging and checkpoints."""

from hybridnav.checkpoint import load_checkpoint, load_policy, load_pretrained, save_checkpoint
from hybridnav.training.config import RunSettings, run_settings
from hybridnav.training.optim import DivergedError
from hybridnav.training.trainer import TrainResult, train

__all__ = [
    "DivergedError",
    "RunSettings",
    "TrainResult",
    "load_checkpoint",
    "load_policy",
    "load_pretrained",
    "run_settings",
    "save_checkpoint",
    "train",
]
