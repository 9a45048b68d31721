"""Networks and the TorchRL modules built on them; :func:`build_network` is the one factory."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn
from torchrl.data import Categorical

from hybridnav.models.mlp import MLP
from hybridnav.models.policies import greedy_policy, ppo_actor, ppo_critic, q_actor

NUM_ACTIONS = 5
MODELS: dict[str, type[nn.Module]] = {"mlp": MLP}


def action_spec(device: torch.device | str = "cpu") -> Categorical:
    """One env's action: ``Categorical(5)`` int64 ids, shape () (0 up, 1 down, 2 left, 3 right, 4 idle)."""
    return Categorical(NUM_ACTIONS, shape=(), dtype=torch.int64, device=device)


def build_network(model: Any, obs_shape: Sequence[int], out_features: int) -> nn.Module:
    """The network named by ``model.name`` (``model`` group settings, a dataclass or a mapping).

    Args:
        model: has ``name`` and ``hidden`` (``ModelSettings`` or the stored config dict).
        obs_shape: one observation, e.g. ``(6, 15, 15)``.
        out_features: 5 for logits / Q-values, 1 for a value.
    """
    get = model.get if isinstance(model, dict) else lambda k: getattr(model, k)
    name = get("name")
    if name not in MODELS:
        raise ValueError(f"config key 'model.name' must be one of {sorted(MODELS)}, got {name!r}")
    return MODELS[name](obs_shape, out_features, hidden=int(get("hidden")))


__all__ = [
    "MLP",
    "action_spec",
    "MODELS",
    "NUM_ACTIONS",
    "build_network",
    "greedy_policy",
    "ppo_actor",
    "ppo_critic",
    "q_actor",
]
