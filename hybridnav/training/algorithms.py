"""What the trainer calls on a learner (:class:`Algorithm`), and the one place a learner is built from
config: :func:`build_algorithm` (the names it accepts are the table :data:`hybridnav.config.ALGORITHMS`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from hybridnav.config import ALGO_NAMES, ALGORITHMS
from hybridnav.models import uses_action_mask
from hybridnav.models.precision import set_precision
from hybridnav.training.config import RunSettings
from hybridnav.training.dqn import DQN
from hybridnav.training.ppo import PPO


@runtime_checkable
class Algorithm(Protocol):
    """A learner as the training loop drives it (:class:`~hybridnav.training.ppo.PPO`,
    :class:`~hybridnav.training.dqn.DQN`). Per collected batch the loop calls :meth:`on_batch`,
    :meth:`set_progress`, then :meth:`update`; evaluations run :meth:`greedy`; checkpoints hold
    :meth:`state_dict`."""

    name: str  #: ``algo.name``
    #: the collector's policy: reads ``"observation"`` (and ``"action_mask"``), writes ``"action"``
    policy: TensorDictModuleBase

    @property
    def networks(self) -> tuple[torch.nn.Module, ...]:
        """Every trained network (for ``train.precision`` and float32 evaluations)."""
        ...

    def greedy(self) -> TensorDictModuleBase:
        """The deterministic policy (argmax actions) that evaluations run."""
        ...

    def on_batch(self, frames: int) -> None:
        """A batch of ``frames`` env steps was collected (exploration schedules advance)."""
        ...

    def set_progress(self, fraction: float) -> None:
        """The share of the frame budget done before this batch, in [0, 1] (learning-rate schedules)."""
        ...

    def update(self, batch: TensorDictBase, train_actor: bool = True) -> dict[str, float]:
        """Learn from one collected batch; returns the logged losses. ``train_actor=False`` trains only
        the value side (the critic's warm-up after an imitation warm start)."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """The checkpoint entries of the learner (networks, optimizer, schedules)."""
        ...

    def load_state_dict(self, payload: dict[str, Any]) -> None:
        """Restore from a checkpoint payload written with :meth:`state_dict`'s entries."""
        ...

    def load_weights(self, payload: dict[str, Any]) -> bool:
        """Load only the networks of a checkpoint payload (``train.init_from``); the optimizer and the
        schedules stay fresh. False when the payload lacks the value side (PPO's critic: an exported
        model holds the actor only), which then starts fresh."""
        ...


def build_algorithm(
    settings: RunSettings, obs_shape: Sequence[int], action_spec: TensorSpec, device: torch.device
) -> Algorithm:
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
