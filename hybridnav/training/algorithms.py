"""The one table of algorithm names (``algo.name``) and the one place an algorithm is built from config.

Every place that needs to know which algorithms exist reads :data:`ALGORITHMS`: the validation of
``algo.name``, the schema an ``algo`` node is checked against, the learner :func:`build_algorithm` makes,
and the learned policy (``eval.py policy=ppo|dqn``) a checkpoint of that algorithm is evaluated as.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torchrl.data import TensorSpec

from hybridnav.config import ALGO_SCHEMAS, DQNSettings, PPOSettings
from hybridnav.models import uses_action_mask
from hybridnav.models.precision import set_precision

if TYPE_CHECKING:
    from hybridnav.training.config import RunSettings
    from hybridnav.training.dqn import DQN
    from hybridnav.training.ppo import PPO


@dataclass(frozen=True)
class AlgorithmSpec:
    """One entry of :data:`ALGORITHMS`."""

    #: learner family: ``ppo`` (:class:`~hybridnav.training.ppo.PPO`) or ``dqn``; also the schema of the
    #: ``algo`` node (``conf/algo/*.yaml`` extend ``/schema/algo/<family>``) and the eval policy name
    family: str
    summary: str  #: one line for listings

    @property
    def settings(self) -> type[PPOSettings] | type[DQNSettings]:
        """The dataclass (and Hydra schema) of this algorithm's ``algo`` node."""
        return ALGO_SCHEMAS[self.family]


#: ``algo.name`` -> what it is. ``conf/algo/<name>.yaml`` holds each one's defaults.
ALGORITHMS: dict[str, AlgorithmSpec] = {
    "ppo": AlgorithmSpec("ppo", "PPO with our tuned defaults (Adam 3e-4, rewards scaled by 0.01)"),
    "ppo_paper": AlgorithmSpec("ppo", "PPO with the paper's RMSprop 3e-5 and raw Eq. 1 rewards"),
    "dqn": AlgorithmSpec("dqn", "double DQN with the paper's epsilon-greedy schedule"),
}
ALGO_NAMES: tuple[str, ...] = tuple(ALGORITHMS)


def names_of(family: str) -> tuple[str, ...]:
    """The algorithm names of a learner family: ``names_of("ppo") == ("ppo", "ppo_paper")``."""
    return tuple(name for name, spec in ALGORITHMS.items() if spec.family == family)


PPO_NAMES = names_of("ppo")
DQN_NAMES = names_of("dqn")


def build_algorithm(
    settings: RunSettings, obs_shape: Sequence[int], action_spec: TensorSpec, device: torch.device
) -> PPO | DQN:
    """PPO for ``ppo`` / ``ppo_paper``, DQN for ``dqn``; networks from ``settings.model`` at
    ``settings.train.precision``, masked actors when ``settings.world.env.action_mask`` is not ``none``."""
    # The learners are imported here, not at the top: they import the settings of hybridnav.training.config,
    # which reads this table.
    from hybridnav.training.dqn import DQN
    from hybridnav.training.ppo import PPO

    a = settings.algo
    if a.name not in ALGORITHMS:
        raise ValueError(f"config key 'algo.name' must be one of {ALGO_NAMES}, got {a.name!r}")
    cls = {"ppo": PPO, "dqn": DQN}[ALGORITHMS[a.name].family]
    masked = uses_action_mask(settings.world.env)  # env.action_mask: the actors read "action_mask"
    algo = cls(a, settings.model, obs_shape, action_spec, settings.train.frames_per_batch, device, masked)
    set_precision(algo.networks, settings.train.precision)  # train.precision: fp32 or bf16 products
    return algo
