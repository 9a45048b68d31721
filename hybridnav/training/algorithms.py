"""The one place an algorithm is built from config (``algo.name``)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import TensorSpec

from hybridnav.models import uses_action_mask
from hybridnav.training.config import DQN_NAMES, PPO_NAMES, RunSettings
from hybridnav.training.dqn import DQN
from hybridnav.training.ppo import PPO

Algorithm = PPO | DQN


def build_algorithm(
    settings: RunSettings, obs_shape: Sequence[int], action_spec: TensorSpec, device: torch.device
) -> Algorithm:
    """PPO for ``ppo`` / ``ppo_paper``, DQN for ``dqn``; networks from ``settings.model``, masked actors
    when ``settings.world.env.action_mask`` is not ``none``."""
    a = settings.algo
    if a.name in PPO_NAMES:
        cls = PPO
    elif a.name in DQN_NAMES:
        cls = DQN
    else:
        raise ValueError(
            f"config key 'algo.name' must be one of {list(PPO_NAMES + DQN_NAMES)}, got {a.name!r}"
        )
    masked = uses_action_mask(settings.world.env)  # env.action_mask: the actors read "action_mask"
    return cls(a, settings.model, obs_shape, action_spec, settings.train.frames_per_batch, device, masked)
