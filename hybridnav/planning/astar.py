"""Single-query A* and BFS on 4-connected, unit-cost occupancy grids.

Grids are bool array-likes of shape ``(H, W)`` with ``True`` meaning blocked.  Cells are
``(row, col)`` tuples.  Internally both searches run on a copy of the grid padded with a ring of
blocked cells, so neighbours are plain flat-index offsets with no bounds checks.
"""

from __future__ import annotations

import operator
from collections import deque
from collections.abc import Sequence
from heapq import heappop, heappush

import numpy as np

from hybridnav.maps.cells import cell_to_rc, rc_to_cell

__all__ = ["astar", "bfs_distances"]

Cell = tuple[int, int]


def _as_grid(blocked) -> np.ndarray:
    grid = np.asarray(blocked)
    if grid.ndim != 2:
        raise ValueError(f"blocked must be a 2-D (H, W) grid, got an array of shape {grid.shape}")
    return grid.astype(bool, copy=False)


def _as_cell(cell: Sequence[int], name: str, grid: np.ndarray) -> Cell:
    try:
        r, c = cell
        r, c = operator.index(r), operator.index(c)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (row, col) pair of integers, got {cell!r}") from None
    h, w = grid.shape
    if not (0 <= r < h and 0 <= c < w):
        raise ValueError(f"{name} {(r, c)} is outside the grid of shape {(h, w)}")
    if grid[r, c]:
        raise ValueError(f"{name} {(r, c)} is on a blocked cell")
    return (r, c)


def _padded_passable(grid: np.ndarray) -> bytearray:
    """Row-major bytes of the grid padded by one blocked cell on every side; 1 = passable."""
    h, w = grid.shape
    free = np.zeros((h + 2, w + 2), dtype=np.uint8)
    free[1:-1, 1:-1] = ~grid
    return bytearray(free.tobytes())


def astar(blocked, start: Sequence[int], goal: Sequence[int]) -> list[Cell] | None:
    """Shortest 4-connected path from ``start`` to ``goal`` on a unit-cost grid.

    Args:
        blocked: bool array-like of shape ``(H, W)``; ``True`` (non-zero) where blocked.
        start: ``(row, col)`` of the start cell.
        goal: ``(row, col)`` of the goal cell.

    Returns:
        The list of ``(row, col)`` cells from ``start`` to ``goal`` inclusive (so its length is the
        BFS distance + 1), or ``None`` if the goal is unreachable.  ``start == goal`` gives
        ``[start]``.  The result is deterministic: the open list is ordered by ``f = g + h``
        (Manhattan ``h``), then by larger ``g``, then by insertion order; neighbours are expanded
        in the order up, down, left, right.

    Raises:
        ValueError: ``blocked`` is not 2-D, or ``start`` / ``goal`` is not an integer pair, lies
            outside the grid, or is on a blocked cell (the message names which and its value).
    """
    grid = _as_grid(blocked)
    sr, sc = _as_cell(start, "start", grid)
    gr, gc = _as_cell(goal, "goal", grid)
    if (sr, sc) == (gr, gc):
        return [(sr, sc)]

    h, w = grid.shape
    wp = w + 2
    n = (h + 2) * wp
    # ``open_ok[i]`` is 1 while cell i is passable and not yet expanded (closed).
    open_ok = _padded_passable(grid)
    rows = np.abs(np.arange(h + 2) - (gr + 1))
    cols = np.abs(np.arange(wp) - (gc + 1))
    heur = (rows[:, None] + cols[None, :]).ravel().tolist()

    s = rc_to_cell(sr + 1, sc + 1, wp)  # flat cells of the padded grid
    t = rc_to_cell(gr + 1, gc + 1, wp)
    offsets = (-wp, wp, -1, 1)  # up, down, left, right
    inf = n + 1
    g = [inf] * n
    parent = [-1] * n
    g[s] = 0
    counter = 0
    heap = [(heur[s], 0, counter, s)]  # (f, -g, insertion order, flat index)
    found = False
    while heap:
        _, neg_g, _, u = heappop(heap)
        if not open_ok[u]:
            continue  # stale entry of an already expanded cell
        if u == t:
            found = True
            break
        open_ok[u] = 0
        gv = 1 - neg_g
        for d in offsets:
            v = u + d
            if open_ok[v] and gv < g[v]:
                g[v] = gv
                parent[v] = u
                counter += 1
                heappush(heap, (gv + heur[v], -gv, counter, v))
    if not found:
        return None

    path: list[Cell] = []
    u = t
    while u != -1:
        r, c = cell_to_rc(u, wp)
        path.append((r - 1, c - 1))
        u = parent[u]
    path.reverse()
    return path


def bfs_distances(blocked, source: Sequence[int]) -> np.ndarray:
    """4-connected BFS distances (in steps) from ``source`` to every cell.

    Args:
        blocked: bool array-like of shape ``(H, W)``; ``True`` (non-zero) where blocked.
        source: ``(row, col)`` of a free cell.

    Returns:
        ``np.ndarray`` of dtype ``int32`` and shape ``(H, W)``: the distance from ``source``
        (0 at ``source``), ``-1`` for blocked or unreachable cells.

    Raises:
        ValueError: same input checks as :func:`astar` (for ``source``).
    """
    grid = _as_grid(blocked)
    sr, sc = _as_cell(source, "source", grid)
    h, w = grid.shape
    wp = w + 2
    unvisited = _padded_passable(grid)
    dist = [-1] * ((h + 2) * wp)
    s = (sr + 1) * wp + (sc + 1)
    dist[s] = 0
    unvisited[s] = 0
    queue = deque([s])
    offsets = (-wp, wp, -1, 1)
    while queue:
        u = queue.popleft()
        du = dist[u] + 1
        for d in offsets:
            v = u + d
            if unvisited[v]:
                unvisited[v] = 0
                dist[v] = du
                queue.append(v)
    out = np.asarray(dist, dtype=np.int32).reshape(h + 2, wp)
    return np.ascontiguousarray(out[1:-1, 1:-1])
