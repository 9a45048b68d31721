"""Networks and the TorchRL modules built on them; :func:`build_network` is the one factory."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import MISSING, fields
from typing import Any

import torch
from torch import nn
from torchrl.data import Categorical

from hybridnav.config import MODEL_SCHEMAS
from hybridnav.models.actors import MASK_KEY, greedy_policy, ppo_actor, ppo_critic, q_actor
from hybridnav.models.cnn import CNN
from hybridnav.models.mlp import MLP
from hybridnav.models.recurrent import RecurrentNetworks

NUM_ACTIONS = 5
MODELS: dict[str, type[nn.Module]] = {"mlp": MLP, "cnn": CNN, "gru": RecurrentNetworks}


def action_spec(device: torch.device | str = "cpu") -> Categorical:
    """One env's action: ``Categorical(5)`` int64 ids, shape () (0 up, 1 down, 2 left, 3 right, 4 idle)."""
    return Categorical(NUM_ACTIONS, shape=(), dtype=torch.int64, device=device)


def uses_action_mask(env: Any) -> bool:
    """Whether the env settings put an ``"action_mask"`` in the env's outputs, so the actors must read it.

    Args:
        env: the ``env`` settings (:class:`~hybridnav.config.EnvSettings`) or a stored config's ``env``
            node (a mapping; a checkpoint from before ``env.action_mask`` existed means ``none``).
    """
    mode = env.get("action_mask", "none") if isinstance(env, dict) else env.action_mask
    return mode not in (None, "none")


def build_network(model: Any, obs_shape: Sequence[int], out_features: int) -> nn.Module:
    """The network named by ``model.name`` (``model`` group settings, a dataclass or a mapping).

    Args:
        model: the ``model`` settings (:data:`hybridnav.config.ModelSettings`) or a stored config's
            ``model`` node: ``name`` and the fields of that option's schema
            (:data:`hybridnav.config.MODEL_SCHEMAS`), which are the network's keyword arguments.
        obs_shape: one observation, e.g. ``(6, 15, 15)``.
        out_features: 5 for logits / Q-values, 1 for a value.
    """
    get = model.get if isinstance(model, dict) else lambda k: getattr(model, k)
    name = get("name")
    if name not in MODELS:
        raise ValueError(f"config key 'model.name' must be one of {sorted(MODELS)}, got {name!r}")
    kwargs = {f.name: get(f.name) for f in fields(MODEL_SCHEMAS[name]) if f.name != "name"}
    if isinstance(model, dict):  # a stored config from before a key with a plain default existed
        for f in fields(MODEL_SCHEMAS[name]):
            if f.name in kwargs and f.name not in model and f.default is not MISSING:
                kwargs[f.name] = f.default
    missing = [key for key, value in kwargs.items() if value is None]
    if missing:
        raise ValueError(f"config key 'model.{missing[0]}' is needed for model.name={name!r}")
    return MODELS[name](obs_shape, out_features, **kwargs)


__all__ = [
    "MASK_KEY",
    "CNN",
    "MLP",
    "action_spec",
    "MODELS",
    "NUM_ACTIONS",
    "build_network",
    "greedy_policy",
    "ppo_actor",
    "ppo_critic",
    "q_actor",
    "RecurrentNetworks",
    "uses_action_mask",
]
