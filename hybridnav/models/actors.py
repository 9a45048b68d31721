"""TorchRL modules around the networks: the PPO actor and critic, the DQN Q-actor, greedy policies.

(What drives the robot in ``eval.py``, classical planners and these learned modules wrapped, is
:mod:`hybridnav.rollout.policies`.)

Every module reads ``"observation"`` (B, 2*N_t, S, S) float from a tensordict; actions are ``int64``
ids of shape (B,) as the env's ``Categorical(5)`` action spec expects. With ``action_mask=True`` (the
env runs with ``env.action_mask`` other than ``none``) they also read ``"action_mask"`` (B, 5) bool and
never choose a masked action: the PPO actor samples from a ``MaskedCategorical``, the Q-actor and the
greedy policies take the argmax over the allowed actions only (TorchRL's ``action_mask_key`` idiom).
A :class:`~hybridnav.models.recurrent.RecurrentNetworks` (``model=gru``) also reads and writes its
recurrent state and ``"is_init"`` (see :mod:`hybridnav.models.recurrent`).
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torch.distributions import Categorical
from torchrl.data import TensorSpec
from torchrl.modules import MaskedCategorical, ProbabilisticActor, QValueActor, ValueOperator

from hybridnav.models.recurrent import MEMORY_KEY, RecurrentNetworks

OBS_KEY = "observation"
MASK_KEY = "action_mask"


def masked_scores(scores: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """``scores`` (B, A) with the actions ``mask`` (B, A) bool forbids (False) set to -inf, so that neither
    an argmax nor a softmax picks them; ``scores`` itself when ``mask`` is None."""
    return scores if mask is None else scores.masked_fill(~mask, float("-inf"))


def masked_argmax(scores: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """The best allowed action ids (B,) int64 of ``scores`` (B, A): the one masked argmax."""
    return masked_scores(scores, mask).argmax(-1)


class Argmax(nn.Module):
    """Wraps a network producing scores (B, A) and returns the best action ids (B,) int64.

    With a ``mask`` (B, A) bool only the allowed (True) actions compete.
    """

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        return masked_argmax(self.net(obs), mask)  # (B, A) scores -> (B,)


def ppo_actor(
    net: nn.Module, action_spec: TensorSpec, action_mask: bool = False, in_key: str = OBS_KEY
) -> ProbabilisticActor:
    """Stochastic PPO actor: ``net`` gives logits (B, 5), a categorical samples ``"action"`` (B,).

    With ``action_mask`` the distribution is ``MaskedCategorical(logits, mask=td["action_mask"])``:
    masked actions have probability 0 (log-prob -inf) and are never sampled. ``in_key`` is what ``net``
    reads (the observation, or a precomputed hidden layer for the PPO loss's fused first layers). A
    :class:`~hybridnav.models.recurrent.RecurrentNetworks` gives the logits of its trunk and actor head.
    """
    if isinstance(net, RecurrentNetworks):
        logits: TensorDictModuleBase = net.logits_module()
    else:
        logits = TensorDictModule(net, in_keys=[in_key], out_keys=["logits"])
    if action_mask:
        in_keys: list[str] | dict[str, str] = {"logits": "logits", "mask": MASK_KEY}
        distribution: type = MaskedCategorical
    else:
        in_keys, distribution = ["logits"], Categorical
    return ProbabilisticActor(
        module=logits,
        in_keys=in_keys,
        out_keys=["action"],
        spec=action_spec,
        distribution_class=distribution,
        return_log_prob=True,
    )


def ppo_critic(net: nn.Module, in_key: str = OBS_KEY) -> TensorDictModuleBase:
    """State value ``"state_value"`` (B, 1) from ``net`` with one output, reading ``in_key``; for a
    :class:`~hybridnav.models.recurrent.RecurrentNetworks` its trunk and critic head."""
    if isinstance(net, RecurrentNetworks):
        return net.value_module()
    return ValueOperator(net, in_keys=[in_key])


def q_actor(net: nn.Module, action_spec: TensorSpec, action_mask: bool = False) -> QValueActor:
    """Greedy Q actor for DQN: writes ``"action_value"`` (B, 5), ``"chosen_action_value"``, ``"action"``.

    With ``action_mask`` the Q-values of masked actions are replaced by the dtype's lowest value before
    the argmax (``action_mask_key="action_mask"``), so the greedy action and the max over next actions
    in the TD target range over allowed actions only.
    """
    return QValueActor(
        net,
        in_keys=[OBS_KEY],
        spec=action_spec,
        action_space="categorical",
        action_mask_key=MASK_KEY if action_mask else None,
    )


def greedy_policy(net: nn.Module, action_mask: bool = False) -> TensorDictModuleBase:
    """Deterministic policy: ``"action"`` = argmax of ``net`` (logits for PPO, Q-values for DQN), over
    the actions ``"action_mask"`` allows when ``action_mask``. For a
    :class:`~hybridnav.models.recurrent.RecurrentNetworks`: its trunk, then the argmax of its actor head
    (the caller carries the recurrent state: :class:`~hybridnav.rollout.policies.LearnedPolicy`)."""
    if isinstance(net, RecurrentNetworks):
        in_keys = [MEMORY_KEY, MASK_KEY] if action_mask else [MEMORY_KEY]
        head = TensorDictModule(Argmax(net.actor_head), in_keys=in_keys, out_keys=["action"])
        return TensorDictSequential(net.trunk(), head)
    in_keys = [OBS_KEY, MASK_KEY] if action_mask else [OBS_KEY]
    return TensorDictModule(Argmax(net), in_keys=in_keys, out_keys=["action"])
