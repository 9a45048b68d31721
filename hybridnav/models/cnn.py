"""A small convolutional encoder over the stacked field of view (``model=cnn``).

The observation is an image: 2 * N_t channels (for each of the N_t frames, the field of view and the
guidance) on the S x S window centred on the robot. 3x3 convolutions see each cell with its
neighbours, the same filter everywhere in the window, which is what avoidance needs ("is a moving
obstacle on or next to the guidance cell ahead?"); G2RL and Learn-to-Follow use CNN/ResNet encoders
for the same reason. It is kept small for a 2-core CPU, where convolutions cost far more per
parameter than the MLP's one matrix product: the first convolution already has stride 2, so no layer
runs at the full 15 x 15 resolution.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class CNN(nn.Module):
    """``[conv3x3 -> ReLU] * len(channels) -> flatten -> Linear(hidden) -> ReLU -> Linear(out)``.

    One 3x3 convolution (padding 1) per entry of ``channels``, with the stride of the same entry of
    ``strides`` (a stride-2 layer turns S x S into ceil(S / 2) x ceil(S / 2)). With the paper's FOV
    ``(6, 15, 15)`` and the defaults (``channels = (16, 32)``, ``strides = (2, 1)``, ``hidden = 128``)
    that is 6 -> 16 channels at 8 x 8, 16 -> 32 at 8 x 8 (each output sees a 7 x 7 patch), then
    2048 -> 128 -> ``out_features``. The same shape with ``out_features = 1`` is the PPO critic and
    with 5 the actor's logits or the DQN Q-values.

    Args:
        obs_shape: one observation ``(C, S, S)``, e.g. ``(6, 15, 15)``; leading batch dims are kept.
        out_features: logits, Q-values or 1 for a value.
        channels: output channels of each convolution, at least one.
        strides: stride of each convolution (1 or 2), as many as ``channels``.
        hidden: width of the fully connected hidden layer.

    ``compute_dtype`` (set by :func:`~hybridnav.models.precision.set_precision`) is the autocast dtype of
    the convolutions and the hidden layer; None (the default) is plain float32. The output layer, and
    so the logits or values, stay float32.
    """

    compute_dtype: torch.dtype | None = None

    def __init__(
        self,
        obs_shape: Sequence[int],
        out_features: int,
        channels: Sequence[int] = (16, 32),
        strides: Sequence[int] = (2, 1),
        hidden: int = 128,
    ):
        super().__init__()
        self.obs_shape = tuple(int(d) for d in obs_shape)
        if len(self.obs_shape) != 3:
            raise ValueError(f"CNN needs observations of shape (C, H, W), got {self.obs_shape}")
        self.channels = tuple(int(c) for c in channels)
        self.strides = tuple(int(s) for s in strides)
        if not self.channels or min(self.channels) < 1:
            raise ValueError(f"config key 'model.channels' must list positive ints, got {channels!r}")
        if len(self.strides) != len(self.channels) or not set(self.strides) <= {1, 2}:
            raise ValueError(f"config key 'model.strides' must be 1 or 2 per channel entry, got {strides!r}")
        c_in, height, width = self.obs_shape
        layers: list[nn.Module] = []
        for c_out, stride in zip(self.channels, self.strides, strict=True):
            layers += [nn.Conv2d(c_in, c_out, kernel_size=3, stride=stride, padding=1), nn.ReLU()]
            c_in = c_out
            height, width = (height - 1) // stride + 1, (width - 1) // stride + 1  # kernel 3, padding 1
        self.encoder = nn.Sequential(*layers)
        self.in_features = c_in * height * width  # flattened encoder output
        self.hidden = nn.Linear(self.in_features, hidden)
        self.out = nn.Linear(hidden, out_features)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # obs: (*B, 2*N_t, S, S) float -> (*B, out_features)
        lead = obs.shape[: obs.dim() - 3]
        dtype = self.compute_dtype
        with torch.autocast(obs.device.type, dtype=dtype or torch.bfloat16, enabled=dtype is not None):
            x = self.encoder(obs.reshape(-1, *self.obs_shape))  # (prod B, C_last, S', S')
            x = self.hidden(x.flatten(1))
        x = self.out(torch.relu(x.float()))
        return x.view(*lead, x.shape[-1])
