"""The one place a learner is built from config: :func:`build_algorithm` (the names it accepts are the
table :data:`hybridnav.config.ALGORITHMS`)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import TensorSpec

from hybridnav.config import ALGO_NAMES, ALGORITHMS
from hybridnav.models import uses_action_mask
from hybridnav.models.precision import set_precision
from hybridnav.training.config import RunSettings
from hybridnav.training.dqn import DQN
from hybridnav.training.ppo import PPO


def build_algorithm(
    settings: RunSettings, obs_shape: Sequence[int], action_spec: TensorSpec, device: torch.device
) -> PPO | DQN:
    """PPO for ``ppo`` / ``ppo_paper``, DQN for ``dqn``; networks from ``settings.model`` at
    ``settings.train.precision``, masked actors when ``settings.world.env.action_mask`` is not ``none``."""
    a = settings.algo
    if a.name not in ALGORITHMS:
        raise ValueError(f"config key 'algo.name' must be one of {ALGO_NAMES}, got {a.name!r}")
    cls = {"ppo": PPO, "dqn": DQN}[ALGORITHMS[a.name].family]
    masked = uses_action_mask(settings.world.env)  # env.action_mask: the actors read "action_mask"
    algo = cls(a, settings.model, obs_shape, action_spec, settings.train.frames_per_batch, device, masked)
    set_precision(algo.networks, settings.train.precision)  # train.precision: fp32 or bf16 products
    return algo
