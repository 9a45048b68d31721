"""The paper's encoder (section IV.A): flatten the stacked FOV, one hidden layer, one output layer."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from hybridnav.models.precision import mixed_linear


class MLP(nn.Module):
    """``flatten -> Linear(in, hidden) -> ReLU -> Linear(hidden, out)``.

    With the paper's FOV (``2 * N_t * H_l * W_l = 2 * 3 * 15 * 15 = 1350`` inputs), ``hidden = 128`` and
    ``out = 5`` this is exactly the 1350x128 and 128x5 layers of section IV.A. The same shape with
    ``out = 1`` is the PPO critic and with ``out = 5`` the DQN Q-network.

    Args:
        obs_shape: shape of one observation, e.g. ``(6, 15, 15)``; leading batch dims are kept.
        out_features: logits, Q-values or 1 for a value.
        hidden: width of the hidden layer.

    ``compute_dtype`` (set by :func:`~hybridnav.models.precision.set_precision`) is the autocast dtype of
    the first layer's product; None (the default) is plain float32.
    """

    compute_dtype: torch.dtype | None = None

    def __init__(self, obs_shape: Sequence[int], out_features: int, hidden: int = 128):
        super().__init__()
        self.obs_shape = tuple(int(d) for d in obs_shape)
        self.in_features = math.prod(self.obs_shape)
        self.hidden = nn.Linear(self.in_features, hidden)
        self.out = nn.Linear(hidden, out_features)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # obs: (*B, 2*N_t, S, S) float -> (*B, out_features)
        x = obs.reshape(*obs.shape[: obs.dim() - len(self.obs_shape)], self.in_features)
        h = mixed_linear(x, self.hidden.weight, self.hidden.bias, self.compute_dtype)
        return self.out(torch.relu(h))


class MLPHead(nn.Module):
    """The part of an :class:`MLP` after its first layer, ``ReLU -> Linear(hidden, out)``, sharing the
    MLP's output layer: it maps the first layer's output to the MLP's output."""

    def __init__(self, mlp: MLP):
        super().__init__()
        self.out = mlp.out

    def forward(self, hidden: torch.Tensor) -> torch.Tensor:
        return self.out(torch.relu(hidden))


def fused_first_layers(nets: Sequence[MLP], obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The first-layer outputs of several MLPs on the same observations, as one matmul.

    The layers' weights and biases are concatenated (with gradients flowing back to each), so the result
    is the same as ``net.hidden(flat_obs)`` for each net, in one ``(B, in) @ (in, sum of hidden)`` product
    instead of one per net, at the first net's ``compute_dtype`` (all of them are set together by
    :func:`~hybridnav.models.precision.set_precision`).
    """
    x = obs.reshape(*obs.shape[: obs.dim() - len(nets[0].obs_shape)], nets[0].in_features)
    weight = torch.cat([n.hidden.weight for n in nets])
    bias = torch.cat([n.hidden.bias for n in nets])
    hidden = mixed_linear(x, weight, bias, nets[0].compute_dtype)
    return hidden.split([n.hidden.out_features for n in nets], dim=-1)
