"""Random maps: H x W grids with exactly ``round(density * H * W)`` blocked cells, drawn uniformly.

:func:`random_maps` draws every set of that many cells with equal probability by a partial
Fisher-Yates shuffle per map, compiled with numba, consuming ``round(density * H * W)`` float64
uniforms per map from the ``torch.Generator`` it is given and nothing else; :func:`random_maps_ranged`
does the same with a density per map.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit


def num_blocked(height: int, width: int, density: float) -> int:
    """Blocked cells of an H x W random map of static density ``density``."""
    return int(round(density * height * width))


@njit(cache=True, nogil=True)
def _fisher_yates_block(u, out):
    """Block ``u.shape[1]`` distinct cells of each row of ``out`` (M, C) bool (all False on entry):
    row i's cells are the first picks of a Fisher-Yates shuffle driven by the uniforms ``u[i]``."""
    m, c = out.shape
    k = u.shape[1]
    perm = np.empty(c, np.int32)
    for i in range(m):
        for j in range(c):
            perm[j] = j
        for j in range(k):
            pick = j + int(u[i, j] * (c - j))
            if pick >= c:  # u < 1, but guard the float product
                pick = c - 1
            cell = perm[pick]
            perm[pick] = perm[j]
            perm[j] = cell
            out[i, cell] = True


def random_maps(
    count: int, height: int, width: int, density: float, generator: torch.Generator
) -> np.ndarray:
    """(count, H, W) bool numpy maps, True = blocked, with exactly ``num_blocked`` blocked cells each."""
    k = num_blocked(height, width, density)
    out = np.zeros((count, height * width), dtype=np.bool_)
    if k:
        u = torch.rand(count, k, generator=generator, dtype=torch.float64, device=generator.device)
        _fisher_yates_block(u.cpu().numpy(), out)
    return out.reshape(count, height, width)


@njit(cache=True, nogil=True)
def _fisher_yates_block_k(u, k, out):
    """:func:`_fisher_yates_block` with ``k[i]`` blocked cells in row i (the first ``k[i]`` uniforms)."""
    m, c = out.shape
    perm = np.empty(c, np.int32)
    for i in range(m):
        for j in range(c):
            perm[j] = j
        for j in range(k[i]):
            pick = min(j + int(u[i, j] * (c - j)), c - 1)
            cell = perm[pick]
            perm[pick] = perm[j]
            perm[j] = cell
            out[i, cell] = True


def random_maps_ranged(
    count: int, height: int, width: int, density: np.ndarray, generator: torch.Generator
) -> np.ndarray:
    """:func:`random_maps` with a density per map (``density`` (count,) float): map i has exactly
    ``num_blocked(H, W, density[i])`` blocked cells."""
    k = np.array([num_blocked(height, width, float(d)) for d in density], dtype=np.int64)
    out = np.zeros((count, height * width), dtype=np.bool_)
    kmax = int(k.max()) if count else 0
    if kmax:
        u = torch.rand(count, kmax, generator=generator, dtype=torch.float64, device=generator.device)
        _fisher_yates_block_k(u.cpu().numpy(), k, out)
    return out.reshape(count, height, width)
