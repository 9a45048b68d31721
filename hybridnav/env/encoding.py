"""What the env's step reads from a pool of worlds, encoded once per pool, where the pool is generated.

:class:`PoolEncoding` holds, for P worlds, the padded grids the observation and the dynamics gather
from, the obstacles' routes in the env's compact cell dtype, the per-world scalars a reset copies, and
with ``guidance.replan`` the padded goal distances and descent moves. :func:`encode_worlds` builds it
from :class:`~hybridnav.worlds.Worlds`; :meth:`PoolEncoding.take` and :func:`cat_encodings` keep the
in-flight episodes' rows when a fresh pool replaces the old one, so that switch copies only the
compact arrays, never re-encodes the pool.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from numba import njit

from hybridnav.worlds import Worlds, dist_dtype

BLOCKED = -2  # grid value of static obstacles and of the padding outside the map


@dataclass
class PoolEncoding:
    """P encoded worlds of one pool (all tensors have the worlds as their first dimension)."""

    #: (P, Hp, Wp) int16/int32: BLOCKED on static cells and the padding, -1 on a free cell off the
    #: guidance, else the cell's index along the guidance (one gather serves the view and the reward)
    grid: torch.Tensor
    #: (P, K, R) int16/int32 obstacle routes, padded with their last cell; an inactive slot's is all the
    #: parked cell H * W (:class:`~hybridnav.worlds.Worlds`)
    routes: torch.Tensor
    #: (P, K) long cells the env steps each obstacle along: the route's length, 2 for an inactive slot (it
    #: claims the parked cell every step, is blocked by itself and so never leaves it)
    route_len: torch.Tensor
    start: torch.Tensor  #: (P,) long robot start (flat cell)
    goal: torch.Tensor  #: (P,) long
    path_len: torch.Tensor  #: (P,) long moves on the guidance
    start_dist: torch.Tensor  #: (P,) long static distance from the start to the goal
    #: with guidance.replan, (P, Hp, Wp): the goal distance (-1 blocked, outside or cut off) and the
    #: padded offset of the descent move (0 on the goal and unreachable cells); else empty (P, 0, 0)
    dist: torch.Tensor
    step: torch.Tensor

    def __len__(self) -> int:
        return self.grid.shape[0]

    def take(self, idx: torch.Tensor) -> PoolEncoding:
        """The encoded worlds at indices ``idx`` (n,) long."""
        return PoolEncoding(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})


def _pad_routes(routes: torch.Tensor, length: int) -> torch.Tensor:
    if routes.shape[2] >= length:
        return routes
    return torch.cat([routes, routes[..., -1:].expand(*routes.shape[:2], length - routes.shape[2])], dim=2)


def cat_encodings(a: PoolEncoding, b: PoolEncoding) -> PoolEncoding:
    """``a`` then ``b`` as one encoding (routes padded to the longer of the two)."""
    r = max(a.routes.shape[2], b.routes.shape[2])
    names = [f.name for f in fields(a) if f.name != "routes"]
    out = {name: torch.cat([getattr(a, name), getattr(b, name)]) for name in names}
    return PoolEncoding(routes=torch.cat([_pad_routes(a.routes, r), _pad_routes(b.routes, r)]), **out)


def encode_worlds(worlds: Worlds, half: int, replan: bool) -> PoolEncoding:
    """Encode ``worlds`` for a field of view of ``2 * half + 1`` cells (padding ``half`` on every side).

    Computed on the host (a compiled loop and numpy) and moved to the worlds' device, wherever the pool
    is generated. In the pool's background thread (``map.prefetch_thread``) torch ops would bring
    torch's intra-op thread team in to compete with the env's step on the same cores, while these stay
    on that one thread.
    """
    dev = worlds.blocked.device
    blocked = worlds.blocked.cpu().numpy()
    p, hh, ww = blocked.shape
    hp, wp = hh + 2 * half, ww + 2 * half
    # every cell index and guidance index is < H * W: the goal field's compact dtype fits them too
    dtype = np.int16 if dist_dtype(hh, ww) == torch.int16 else np.int32
    path, path_len = worlds.path.cpu().numpy(), worlds.path_len.cpu().numpy()
    start = worlds.start.cpu().numpy()
    grid = np.empty((p, hp, wp), dtype=dtype)
    _encode_grids(blocked.reshape(p, -1), path, path_len, hh, ww, half, grid)
    goal_dist = worlds.goal_dist.cpu().numpy()
    start_dist = goal_dist.reshape(p, -1)[np.arange(p), start].astype(np.int64)
    if replan:
        dist, step = _descent_tables(goal_dist, half)
    else:
        dist = step = np.zeros((p, 0, 0), dtype=np.int32)

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(x)).to(dev)

    return PoolEncoding(
        grid=t(grid),
        routes=t(worlds.routes.cpu().numpy().astype(dtype)),
        route_len=worlds.route_len.clamp_min(2),
        start=worlds.start,
        goal=worlds.goal,
        path_len=worlds.path_len,
        start_dist=t(start_dist),
        dist=t(dist),
        step=t(step),
    )


@njit(cache=True, nogil=True)
def _encode_grids(blocked, path, path_len, h, w, half, grid):
    """Fill ``grid`` (P, Hp, Wp): BLOCKED on the padding and static cells, -1 on free cells, then each
    guidance cell's index along the guidance (start 0 .. goal ``path_len``)."""
    p, hp, wp = grid.shape
    for i in range(p):
        for r in range(hp):
            for c in range(wp):
                grid[i, r, c] = BLOCKED
        for r in range(h):
            for c in range(w):
                if not blocked[i, r * w + c]:
                    grid[i, r + half, c + half] = -1
        for j in range(path_len[i] + 1):
            cell = path[i, j]
            grid[i, cell // w + half, cell % w + half] = j


def _descent_tables(goal_dist: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray]:
    """Padded goal distances (P, Hp, Wp) and the padded offset (int32) of each cell's descent move: the
    first of up, down, left, right one move closer (0 on the goal and on unreachable cells)."""
    p, hh, ww = goal_dist.shape
    hp, wp = hh + 2 * half, ww + 2 * half
    h = half
    dist = np.full((p, hp, wp), -1, dtype=goal_dist.dtype)
    dist[:, h : h + hh, h : h + ww] = goal_dist
    inner = dist[:, h : h + hh, h : h + ww]
    neighbours = (  # (offset in the padded grid, distance of that neighbour (P, H, W))
        (-wp, dist[:, h - 1 : h - 1 + hh, h : h + ww]),
        (wp, dist[:, h + 1 : h + 1 + hh, h : h + ww]),
        (-1, dist[:, h : h + hh, h - 1 : h - 1 + ww]),
        (1, dist[:, h : h + hh, h + 1 : h + 1 + ww]),
    )
    offset = np.zeros((p, hh, ww), dtype=np.int32)
    for off, nb in reversed(neighbours):  # the first one found wins
        offset[(nb == inner - 1) & (inner > 0)] = off
    step = np.zeros((p, hp, wp), dtype=np.int32)
    step[:, h : h + hh, h : h + ww] = offset
    return dist, step
