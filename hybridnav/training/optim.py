"""Optimizers by config name, and the finite-value guard every update runs through."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import torch

#: ``algo.optimizer`` choices
OPTIMIZERS = ("adam", "rmsprop")


class DivergedError(RuntimeError):
    """A loss or a parameter became NaN/inf; training stops and the last good checkpoint is kept."""


def make_optimizer(name: str, params: Iterable[torch.nn.Parameter], lr: float) -> torch.optim.Optimizer:
    """``adam`` or ``rmsprop`` (``algo.optimizer``) at learning rate ``lr``."""
    params = list(params)
    if name == "adam":  # one fused kernel per step for all parameters (CPU and CUDA), the same update rule
        return torch.optim.Adam(params, lr=lr, fused=_fusable(params))
    if name == "rmsprop":
        return torch.optim.RMSprop(params, lr=lr)
    raise ValueError(f"config key 'algo.optimizer' must be one of {list(OPTIMIZERS)}, got {name!r}")


def _fusable(params: list[torch.nn.Parameter]) -> bool:
    return bool(params) and all(p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in params)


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


def deferred_step(
    optimizer: torch.optim.Optimizer,
    terms: Mapping[str, torch.Tensor],
    params: list[torch.nn.Parameter],
    max_grad_norm: float | None,
) -> torch.Tensor:
    """:func:`guarded_step` without a host synchronisation: returns a bool tensor, False when a loss
    term or the gradient norm was not finite. Such a step's gradients are zeroed before the optimizer
    sees them, so the parameters stay finite; the caller checks the flags once (e.g. per update) and
    raises :class:`DivergedError` then. Finite steps are exactly :func:`guarded_step`'s."""
    total = sum(terms.values())
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    norm = torch.nn.utils.clip_grad_norm_(params, max_grad_norm if max_grad_norm is not None else math.inf)
    ok = torch.isfinite(total) & torch.isfinite(norm)
    grads = [p.grad for p in params if p.grad is not None]
    if grads:
        keep = ok.to(grads[0].dtype)
        torch._foreach_mul_(grads, keep)  # a finite step: x 1, unchanged
        for g in grads:  # a bad step: x 0 leaves NaN; clear those too (no sync: elementwise)
            torch.nan_to_num_(g, nan=0.0, posinf=0.0, neginf=0.0)
    optimizer.step()
    return ok


def raise_if_bad(flags: list[torch.Tensor], terms: Mapping[str, list[torch.Tensor]]) -> None:
    """One synchronisation for a whole update: raise :class:`DivergedError` if any deferred step was bad,
    naming the first non-finite loss term (``terms`` maps names to per-step values)."""
    if not flags or bool(torch.stack(flags).all()):
        return
    for key, values in terms.items():
        for v in values:
            if not torch.isfinite(v).all():
                raise DivergedError(f"loss term '{key}' became {v.item()}")
    raise DivergedError("gradient norm became non-finite")


def check_finite(losses: Mapping[str, torch.Tensor], modules: Iterable[torch.nn.Module]) -> None:
    """Raise :class:`DivergedError` naming the first non-finite loss term or parameter."""
    for key, value in losses.items():
        if not torch.isfinite(value).all():
            raise DivergedError(f"loss term '{key}' became {value.item()}")
    for module in modules:
        for pname, p in module.named_parameters():
            if not torch.isfinite(p).all():
                raise DivergedError(f"parameter '{pname}' became non-finite")
