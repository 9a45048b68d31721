"""Optimizers by config name, and the finite-value guard every update runs through."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import torch

from hybridnav.training.config import OPTIMIZERS


class DivergedError(RuntimeError):
    """A loss or a parameter became NaN/inf; training stops and the last good checkpoint is kept."""


def make_optimizer(name: str, params: Iterable[torch.nn.Parameter], lr: float) -> torch.optim.Optimizer:
    """``adam`` or ``rmsprop`` (``algo.optimizer``) at learning rate ``lr``."""
    if name == "adam":
        return torch.optim.Adam(params, lr=lr)
    if name == "rmsprop":
        return torch.optim.RMSprop(params, lr=lr)
    raise ValueError(f"config key 'algo.optimizer' must be one of {list(OPTIMIZERS)}, got {name!r}")


def guarded_step(
    optimizer: torch.optim.Optimizer,
    terms: Mapping[str, torch.Tensor],
    params: list[torch.nn.Parameter],
    max_grad_norm: float | None,
) -> None:
    """Backward the sum of ``terms``, clip, step; a non-finite loss term or gradient norm raises
    :class:`DivergedError` *before* the step, so the parameters stay finite."""
    total = sum(terms.values())
    if not torch.isfinite(total):
        bad = next((k for k, v in terms.items() if not torch.isfinite(v)), "total")
        raise DivergedError(f"loss term '{bad}' became {terms.get(bad, total).item()}")
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    norm = torch.nn.utils.clip_grad_norm_(params, max_grad_norm if max_grad_norm is not None else math.inf)
    if not torch.isfinite(norm):
        raise DivergedError(f"gradient norm became {norm.item()}")
    optimizer.step()


def check_finite(losses: Mapping[str, torch.Tensor], modules: Iterable[torch.nn.Module]) -> None:
    """Raise :class:`DivergedError` naming the first non-finite loss term or parameter."""
    for key, value in losses.items():
        if not torch.isfinite(value).all():
            raise DivergedError(f"loss term '{key}' became {value.item()}")
    for module in modules:
        for pname, p in module.named_parameters():
            if not torch.isfinite(p).all():
                raise DivergedError(f"parameter '{pname}' became non-finite")
