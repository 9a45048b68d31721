"""Batched shortest paths on many grids at once (torch, no TorchRL).

Breadth-first search from a source cell, run for M grids in parallel on bit-packed rows: each row of
W cells is stored as ``ceil(W / 63)`` int64 words holding 63 cells each (bit 63 stays clear, so right
shifts are logical). One BFS wave is a handful of shifts, ORs and ANDs on an (M, H, Wd) tensor, so a
50 x 50 grid costs 50 words per wave instead of 2500 bytes.

The frontier of every wave is kept, so a shortest path from any cell back to the source is read off by
stepping to a neighbour in the previous wave. With 4-connected unit costs this is an optimal path, the
same length as A* with the Manhattan heuristic returns (``tests/test_planning_batched.py`` checks it
against :func:`hybridnav.planning.astar`).

Cells are addressed by flat index ``row * W + col`` throughout.
"""

from __future__ import annotations

import torch

BITS = 63  # cells per int64 word; bit 63 unused so values stay non-negative


def num_words(width: int) -> int:
    return (width + BITS - 1) // BITS


def pack(grid: torch.Tensor) -> torch.Tensor:
    """Pack a bool grid (M, H, W) into int64 words (M, H, Wd)."""
    m, h, w = grid.shape
    wd = num_words(w)
    out = torch.zeros(m, h, wd, dtype=torch.int64, device=grid.device)
    bits = grid.to(torch.int64)
    for j in range(wd):  # one pass per word: shift each cell to its bit and OR them together
        cols = bits[..., j * BITS : (j + 1) * BITS]
        shifts = torch.arange(cols.shape[-1], dtype=torch.int64, device=grid.device)
        out[..., j] = (cols << shifts).sum(-1)  # distinct bits, so the sum is an OR
    return out


def unpack(words: torch.Tensor, width: int) -> torch.Tensor:
    """Inverse of :func:`pack`: (M, H, Wd) int64 -> (M, H, W) bool."""
    m, h, wd = words.shape
    shifts = torch.arange(BITS, dtype=torch.int64, device=words.device)
    bits = (words.unsqueeze(-1) >> shifts) & 1
    return bits.view(m, h, wd * BITS)[..., :width].bool()


def _dilate(x: torch.Tensor) -> torch.Tensor:
    """4-neighbourhood of the set ``x`` (M, H, Wd) plus ``x`` itself, before masking."""
    out = x | (x << 1) | (x >> 1)
    if x.shape[-1] > 1:  # carries across words
        out[..., 1:] |= (x[..., :-1] >> (BITS - 1)) & 1
        out[..., :-1] |= (x[..., 1:] & 1) << (BITS - 1)
    out[:, 1:] |= x[:, :-1]
    out[:, :-1] |= x[:, 1:]
    return out


def _bit_at(words: torch.Tensor, cell: torch.Tensor, width: int) -> torch.Tensor:
    """Bit of ``words`` (M, H, Wd) at flat cells ``cell`` (M,) -> (M,) bool."""
    m, h, wd = words.shape
    r, c = cell // width, cell % width
    flat = words.reshape(m, h * wd)
    w = flat.gather(1, (r * wd + c // BITS).unsqueeze(1)).squeeze(1)
    return ((w >> (c % BITS)) & 1).bool()


def _bfs(
    free: torch.Tensor,
    source: torch.Tensor,
    targets: torch.Tensor | None = None,
    max_waves: int | None = None,
    width: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Breadth-first waves from ``source`` on each grid.

    Args:
        free: (M, H, W) bool, True where passable, or the same already packed, (M, H, Wd) int64
            with ``width`` given.
        source: (M,) long flat cells (must be free).
        targets: optional (M,) long flat cells; the search stops once every target is reached
            (otherwise it runs until the frontier is empty everywhere).
        max_waves: optional cap on the number of waves.

    Returns:
        waves: (D, M, H, Wd) int64, wave ``d`` holding the cells at distance exactly ``d``.
        reached: (M, H, Wd) int64, every cell reached (the source's connected component when the
            search ran to completion).
    """
    if free.dtype == torch.bool:
        m, h, w = free.shape
        free_w = pack(free)
    else:
        assert width is not None, "packed grids need their width"
        (m, h, _), w, free_w = free.shape, width, free
    frontier = torch.zeros_like(free_w)
    r, c = source // w, source % w
    frontier.view(m, -1).scatter_(
        1, (r * free_w.shape[-1] + c // BITS).unsqueeze(1), (torch.ones_like(c) << (c % BITS)).unsqueeze(1)
    )
    frontier &= free_w
    reached = frontier.clone()
    waves = [frontier]
    limit = max_waves if max_waves is not None else h * w
    target_dist = None
    if targets is not None:
        target_dist = torch.where(_bit_at(reached, targets, w), 0, -1)
    for d in range(1, limit + 1):
        if target_dist is not None and bool((target_dist >= 0).all()):
            break
        frontier = _dilate(frontier) & free_w & ~reached
        if not bool(frontier.any()):
            break
        reached |= frontier
        waves.append(frontier)
        if target_dist is not None:
            target_dist = torch.where((target_dist < 0) & _bit_at(frontier, targets, w), d, target_dist)
    return torch.stack(waves), reached, target_dist


def bfs_waves(
    free: torch.Tensor,
    source: torch.Tensor,
    targets: torch.Tensor | None = None,
    max_waves: int | None = None,
    width: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Breadth-first waves and reached set; see :func:`_bfs`."""
    waves, reached, _ = _bfs(free, source, targets, max_waves, width)
    return waves, reached


def bfs_to_targets(
    free: torch.Tensor, source: torch.Tensor, targets: torch.Tensor, width: int | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Waves from ``source`` until every target is reached, and each target's distance (M,), -1 if
    unreachable; see :func:`_bfs`."""
    waves, _, dist = _bfs(free, source, targets, None, width)
    return waves, dist


def wave_distance(waves: torch.Tensor, cell: torch.Tensor, width: int) -> torch.Tensor:
    """Distance (M,) long of ``cell`` (M,) from the source, -1 where unreached."""
    d_total = waves.shape[0]
    hits = torch.stack([_bit_at(waves[d], cell, width) for d in range(d_total)])  # (D, M)
    found = hits.any(0)
    dist = hits.to(torch.int64).argmax(0)
    return torch.where(found, dist, torch.full_like(dist, -1))


# Neighbour order for the descent: up, down, left, right (deterministic tie-break).
_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


def descend(waves: torch.Tensor, start: torch.Tensor, dist: torch.Tensor, width: int) -> torch.Tensor:
    """Shortest paths from ``start`` back to the BFS source.

    Args:
        waves: (D, M, H, Wd) from :func:`bfs_waves`.
        start: (M,) long flat cells.
        dist: (M,) long distances of ``start`` (>= 0 everywhere).

    Returns:
        paths: (M, Lmax) long flat cells, ``paths[i, :dist[i] + 1]`` running from ``start[i]`` to the
        source; positions past the end repeat the source.
    """
    d_total, m, h, wd = waves.shape
    flat = waves.reshape(-1)
    lmax = int(dist.max()) + 1 if m else 1
    paths = torch.empty(m, lmax, dtype=torch.int64, device=waves.device)
    cur = start.clone()
    paths[:, 0] = cur
    row_ids = torch.arange(m, device=waves.device)
    for t in range(1, lmax):
        d = dist - t  # wave index wanted for the next cell
        active = d >= 0
        r, c = cur // width, cur % width
        nxt = cur
        chosen = torch.zeros(m, dtype=torch.bool, device=waves.device)
        for dr, dc in _MOVES:
            nr, nc = r + dr, c + dc
            inside = (nr >= 0) & (nr < h) & (nc >= 0) & (nc < width) & active
            nr_c, nc_c = nr.clamp(0, h - 1), nc.clamp(0, width - 1)
            idx = ((d.clamp(min=0) * m + row_ids) * h + nr_c) * wd + nc_c // BITS
            bit = ((flat[idx] >> (nc_c % BITS)) & 1).bool() & inside & ~chosen
            nxt = torch.where(bit, nr_c * width + nc_c, nxt)
            chosen |= bit
        cur = nxt
        paths[:, t] = cur
    return paths


def shortest_paths(
    free: torch.Tensor, start: torch.Tensor, goal: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Shortest 4-connected paths from ``start`` to ``goal`` on each of M grids.

    Returns ``(paths, length)``: paths (M, Lmax) long flat cells from start to goal (padded with the
    goal), length (M,) long number of cells on the path (moves + 1), 0 where no path exists.
    """
    waves, dist = bfs_to_targets(free, goal, start)
    ok = dist >= 0
    paths = descend(waves, start, dist.clamp(min=0), free.shape[-1])
    return paths, torch.where(ok, dist + 1, torch.zeros_like(dist))
