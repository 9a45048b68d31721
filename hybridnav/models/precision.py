"""Mixed precision of the networks' large matrix products (``train.precision``).

``fp32`` (the default) computes everything in float32. ``bf16`` computes the products of the first
layer (the MLP's ``1350 x 128`` layer, >99 % of its FLOPs) or of the CNN's encoder and hidden layer
under :func:`torch.autocast` in bfloat16 (inputs and weights rounded to bfloat16, float32
accumulation), and returns float32: activations after that layer, logits, values, losses, gradients
and the parameters (and so the checkpoints) stay float32. On CPUs with AMX/AVX512-BF16 and on CUDA
those products run several times faster.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager

import torch
from torch import nn

from hybridnav.config import check_choice

#: ``train.precision`` -> the autocast dtype of the large products (None: plain float32).
PRECISIONS: dict[str, torch.dtype | None] = {"fp32": None, "bf16": torch.bfloat16}


def mixed_linear(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, dtype: torch.dtype | None
) -> torch.Tensor:
    """``F.linear(x, weight, bias)``, computed under autocast in ``dtype`` (if set), returned in float32."""
    if dtype is None:
        return nn.functional.linear(x, weight, bias)
    with torch.autocast(x.device.type, dtype=dtype):
        y = nn.functional.linear(x, weight, bias)
    return y.float()


def _layers(nets: Iterable[nn.Module]) -> list[nn.Module]:
    return [m for net in nets for m in net.modules() if hasattr(m, "compute_dtype")]


def set_precision(nets: Iterable[nn.Module], precision: str) -> None:
    """Make every network of ``nets`` (and their submodules) compute its large products at ``precision``."""
    check_choice("train.precision", precision, PRECISIONS)
    for m in _layers(nets):
        m.compute_dtype = PRECISIONS[precision]


@contextmanager
def full_precision(nets: Iterable[nn.Module]) -> Iterator[None]:
    """Run ``nets`` in float32 inside the block (e.g. evaluations during a ``bf16`` run), then restore."""
    layers = _layers(nets)
    saved = [m.compute_dtype for m in layers]
    for m in layers:
        m.compute_dtype = None
    try:
        yield
    finally:
        for m, dtype in zip(layers, saved, strict=True):
            m.compute_dtype = dtype
