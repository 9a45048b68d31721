"""Worlds: everything about an episode that can be decided before it starts, generated in bulk.

A world is a static map, the robot's start and goal, its A* guidance P_g, and the start, goal and
route of every moving obstacle. Worlds are generated many at a time with the batched planner
(:mod:`hybridnav.planning.batched`) so that resetting an environment is a copy, not a search.

All draws use the ``torch.Generator`` passed in; nothing touches global RNG state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from hybridnav.planning.batched import bfs_waves, descend, unpack, wave_distance

MAX_ATTEMPTS = 64  # resampling rounds before a map is declared too small / too dense


@dataclass
class Worlds:
    """P worlds on H x W grids with K moving obstacles each. Cells are flat ``row * W + col``."""

    blocked: torch.Tensor  # (P, H, W) bool, static obstacles
    start: torch.Tensor  # (P,) long, robot start
    goal: torch.Tensor  # (P,) long, robot goal
    path: torch.Tensor  # (P, L) long, guidance cells start..goal, padded with the goal
    path_len: torch.Tensor  # (P,) long, number of moves on the guidance (goal index)
    routes: torch.Tensor  # (P, K, R) long, obstacle routes, padded with their last cell
    route_len: torch.Tensor  # (P, K) long, cells on each route (>= 2)

    @property
    def size(self) -> int:
        return self.blocked.shape[0]

    @property
    def num_obstacles(self) -> int:
        return self.routes.shape[1]

    def path_index(self) -> torch.Tensor:
        """(P, H * W) long: index of each cell along the guidance, -1 off the path."""
        p, h, w = self.blocked.shape
        out = torch.full((p, h * w), -1, dtype=torch.int64, device=self.blocked.device)
        steps = torch.arange(self.path.shape[1], device=self.blocked.device).expand(p, -1)
        valid = steps <= self.path_len.unsqueeze(1)
        # write in reverse so that padded goal repeats cannot overwrite the goal's true index
        out.scatter_(
            1,
            torch.where(valid, self.path, self.goal.unsqueeze(1)),
            torch.where(valid, steps, self.path_len.unsqueeze(1)),
        )
        return out


def random_maps(
    count: int, height: int, width: int, density: float, generator: torch.Generator, device: torch.device
) -> torch.Tensor:
    """(count, H, W) bool maps with exactly round(density * H * W) blocked cells each."""
    n_cells = height * width
    n_blocked = int(round(density * n_cells))
    keys = torch.rand(count, n_cells, generator=generator, device=device)
    blocked = torch.zeros(count, n_cells, dtype=torch.bool, device=device)
    if n_blocked:
        blocked.scatter_(1, keys.topk(n_blocked, dim=1).indices, True)
    return blocked.view(count, height, width)


def _sample_cells(allowed: torch.Tensor, k: int, generator: torch.Generator) -> torch.Tensor:
    """k distinct uniformly drawn cells (M, k) from each row of ``allowed`` (M, C) bool."""
    keys = torch.rand(allowed.shape, generator=generator, device=allowed.device)
    keys = torch.where(allowed, keys, torch.full_like(keys, -1.0))
    return keys.topk(k, dim=1).indices


def _pad_to(x: torch.Tensor, length: int) -> torch.Tensor:
    if x.shape[-1] >= length:
        return x
    return torch.cat([x, x[..., -1:].expand(*x.shape[:-1], length - x.shape[-1])], dim=-1)


def generate_worlds(
    count: int,
    num_obstacles: int,
    generator: torch.Generator,
    *,
    height: int | None = None,
    width: int | None = None,
    density: float = 0.0,
    fixed_map: np.ndarray | torch.Tensor | None = None,
    device: torch.device | str = "cpu",
    chunk_cells: int = 24_000_000,
) -> Worlds:
    """Generate ``count`` solvable worlds.

    Either a fixed map (``fixed_map``, bool (H, W), True = blocked) shared by all worlds, or a new
    random map per world (``height``, ``width``, ``density``). The goal is drawn uniformly among free
    cells; start and the obstacles' starts and goals are distinct free cells drawn uniformly from the
    goal's connected component, so every route exists. A draw whose component is too small is
    redrawn (new map for random maps, new goal for a fixed map); after ``MAX_ATTEMPTS`` rounds a
    ``ValueError`` explains that the map cannot hold the robot and its obstacles.
    """
    device = torch.device(device)
    if fixed_map is not None:
        fixed = torch.as_tensor(np.asarray(fixed_map), dtype=torch.bool, device=device)
        height, width = fixed.shape
    assert height is not None and width is not None
    n_cells = height * width
    need = 2 + 2 * num_obstacles  # goal, start, obstacle starts and goals, all distinct

    blocked = torch.zeros(count, height, width, dtype=torch.bool, device=device)
    goal = torch.zeros(count, dtype=torch.int64, device=device)
    comp = torch.zeros(count, n_cells, dtype=torch.bool, device=device)
    todo = torch.arange(count, device=device)
    for _attempt in range(MAX_ATTEMPTS):
        n = todo.numel()
        if fixed_map is not None:
            maps = fixed.expand(n, height, width)
        else:
            maps = random_maps(n, height, width, density, generator, device)
        free = ~maps
        if not bool(free.view(n, -1).any(1).all()):
            raise ValueError(f"map has no free cell (H={height}, W={width}, static density={density})")
        g = _sample_cells(free.reshape(n, -1), 1, generator).squeeze(1)
        _, reached = bfs_waves(free, g)
        c = unpack(reached, width).reshape(n, -1)
        ok = c.sum(1) >= need
        blocked[todo] = maps
        goal[todo] = g
        comp[todo] = c
        todo = todo[~ok]
        if todo.numel() == 0:
            break
    else:
        raise ValueError(
            f"cannot place start, goal and {num_obstacles} moving obstacles: after {MAX_ATTEMPTS} draws the "
            f"map (H={height}, W={width}, static density={density}) still has no connected free area of "
            f"{need} cells; lower map.static_density or env.dynamic_density, or use a larger map"
        )

    allowed = comp.clone()
    allowed.scatter_(1, goal.unsqueeze(1), False)
    cells = _sample_cells(allowed, need - 1, generator)  # (P, 1 + 2K)
    start = cells[:, 0]
    ob_start = cells[:, 1 : 1 + num_obstacles]
    ob_goal = cells[:, 1 + num_obstacles :]

    free = ~blocked
    # Robot guidance, chunked to bound the memory of the stored waves.
    per_problem = height * ((width + 62) // 63) * 8 * (height + width) * 2
    chunk = max(1, chunk_cells * 8 // max(per_problem, 1))
    paths, lens = [], []
    for i in range(0, count, chunk):
        sl = slice(i, i + chunk)
        waves, _ = bfs_waves(free[sl], goal[sl], targets=start[sl])
        dist = wave_distance(waves, start[sl], width)
        paths.append(descend(waves, start[sl], dist, width))
        lens.append(dist)
    path_len = torch.cat(lens)
    lmax = int(path_len.max()) + 1
    path = torch.cat([_pad_to(p, lmax) for p in paths])

    k = num_obstacles
    if k:
        m = count * k
        of = free.unsqueeze(1).expand(count, k, height, width).reshape(m, height, width)
        os_, og = ob_start.reshape(m), ob_goal.reshape(m)
        r_paths, r_lens = [], []
        for i in range(0, m, chunk):
            sl = slice(i, i + chunk)
            waves, _ = bfs_waves(of[sl], og[sl], targets=os_[sl])
            dist = wave_distance(waves, os_[sl], width)
            r_paths.append(descend(waves, os_[sl], dist, width))
            r_lens.append(dist + 1)
        rmax = max(p.shape[1] for p in r_paths)
        routes = torch.cat([_pad_to(p, rmax) for p in r_paths]).view(count, k, rmax)
        route_len = torch.cat(r_lens).view(count, k)
    else:
        routes = torch.zeros(count, 0, 2, dtype=torch.int64, device=device)
        route_len = torch.zeros(count, 0, dtype=torch.int64, device=device)
    return Worlds(
        blocked=blocked,
        start=start,
        goal=goal,
        path=path,
        path_len=path_len,
        routes=routes,
        route_len=route_len,
    )
