"""Training: validated settings, PPO / DQN from TorchRL parts, the loop, logging and checkpoints."""

from typing import TYPE_CHECKING, Any

from hybridnav.training.checkpoint import load_checkpoint, load_policy, load_pretrained, save_checkpoint
from hybridnav.training.config import RunSettings, run_settings
from hybridnav.training.optim import DivergedError

if TYPE_CHECKING:
    from hybridnav.training.trainer import TrainResult, train


def __getattr__(name: str) -> Any:
    # The loop is imported on first use: it imports the evaluation runner, and evaluation modules import
    # training's tables (hybridnav.training.algorithms), which would otherwise be a cycle.
    if name in ("TrainResult", "train"):
        from hybridnav.training import trainer

        return getattr(trainer, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
