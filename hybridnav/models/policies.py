"""TorchRL modules around the networks: the PPO actor and critic, the DQN Q-actor, greedy policies.

Every module reads ``"observation"`` (B, 2*N_t, S, S) float from a tensordict; actions are ``int64``
ids of shape (B,) as the env's ``Categorical(5)`` action spec expects.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import Categorical
from torchrl.data import TensorSpec
from torchrl.modules import ProbabilisticActor, QValueActor, ValueOperator

OBS_KEY = "observation"


class Argmax(nn.Module):
    """Wraps a network producing scores (B, A) and returns the best action ids (B,) int64."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).argmax(-1)


def ppo_actor(net: nn.Module, action_spec: TensorSpec) -> ProbabilisticActor:
    """Stochastic PPO actor: ``net`` gives logits (B, 5), a categorical samples ``"action"`` (B,)."""
    logits = TensorDictModule(net, in_keys=[OBS_KEY], out_keys=["logits"])
    return ProbabilisticActor(
        module=logits,
        in_keys=["logits"],
        out_keys=["action"],
        spec=action_spec,
        distribution_class=Categorical,
        return_log_prob=True,
    )


def ppo_critic(net: nn.Module) -> ValueOperator:
    """State value ``"state_value"`` (B, 1) from ``net`` with one output."""
    return ValueOperator(net, in_keys=[OBS_KEY])


def q_actor(net: nn.Module, action_spec: TensorSpec) -> QValueActor:
    """Greedy Q actor for DQN: writes ``"action_value"`` (B, 5), ``"chosen_action_value"``, ``"action"``."""
    return QValueActor(net, in_keys=[OBS_KEY], spec=action_spec, action_space="categorical")


def greedy_policy(net: nn.Module) -> TensorDictModule:
    """Deterministic policy: ``"action"`` = argmax of ``net`` (logits for PPO, Q-values for DQN)."""
    return TensorDictModule(Argmax(net), in_keys=[OBS_KEY], out_keys=["action"])
