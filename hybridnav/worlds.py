"""Worlds: everything about an episode that can be decided before it starts, generated in bulk.

A world is a static map, the robot's start and goal, its A* guidance P_g, the goal's static distance
field (for guidance re-anchored at the robot, ``guidance.replan``), and the start, goal and route of
every moving obstacle. Worlds are generated many at a time with the batched planner
(:mod:`hybridnav.planning.batched`) so that resetting an environment is a copy, not a search.

All draws use the ``torch.Generator`` passed in; nothing touches global RNG state.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from hybridnav.planning.astar import astar
from hybridnav.planning.batched import PackedGrids, distance_field, shortest_paths_packed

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
    # (P, H, W) int16 (int32 when H * W >= 2**15): 4-connected moves to the goal on the static map,
    # -1 on static obstacles and cells cut off from the goal
    goal_dist: torch.Tensor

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
        # padding repeats the goal: write it with the goal's own index so duplicates agree
        cells = torch.where(valid, self.path, self.goal.unsqueeze(1))
        out.scatter_(1, cells, torch.where(valid, steps, self.path_len.unsqueeze(1)))
        return out

    def to(self, device: torch.device | str) -> Worlds:
        return Worlds(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def take(self, idx: torch.Tensor) -> Worlds:
        """The worlds at pool indices ``idx`` (n,) long, as a new pool."""
        return Worlds(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    @staticmethod
    def cat(a: Worlds, b: Worlds) -> Worlds:
        """Concatenate two pools on the same grid size (paths and routes padded)."""
        lp = max(a.path.shape[1], b.path.shape[1])
        lr = max(a.routes.shape[2], b.routes.shape[2])
        return Worlds(
            blocked=torch.cat([a.blocked, b.blocked]),
            start=torch.cat([a.start, b.start]),
            goal=torch.cat([a.goal, b.goal]),
            path=torch.cat([_pad_to(a.path, lp), _pad_to(b.path, lp)]),
            path_len=torch.cat([a.path_len, b.path_len]),
            routes=torch.cat([_pad_to(a.routes, lr), _pad_to(b.routes, lr)]),
            route_len=torch.cat([a.route_len, b.route_len]),
            goal_dist=torch.cat([a.goal_dist, b.goal_dist.to(a.goal_dist.dtype)]),
        )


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


def dist_dtype(height: int, width: int) -> torch.dtype:
    """The compact dtype of :attr:`Worlds.goal_dist` on H x W maps (every distance is < H * W)."""
    return torch.int16 if height * width < 2**15 else torch.int32


def goal_distances(blocked: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(M, H, W) goal distance fields of maps ``blocked`` (M, H, W) bool, goals ``goal`` (M,) long."""
    dist = distance_field(PackedGrids.from_free(~blocked), goal)
    return dist.to(dist_dtype(*blocked.shape[1:]))


def _pad_to(x: torch.Tensor, length: int) -> torch.Tensor:
    if x.shape[-1] >= length:
        return x
    return torch.cat([x, x[..., -1:].expand(*x.shape[:-1], length - x.shape[-1])], dim=-1)


def _paths_chunked(
    grids: PackedGrids, start: torch.Tensor, goal: torch.Tensor, chunk: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Shortest paths (M, L) and their move counts (M,), ``chunk`` searches at a time.

    A chunk's BFS runs until its farthest target is reached, so searches are grouped by Manhattan
    distance (a lower bound on the path length): short searches stop early instead of waiting for
    the longest one of a mixed chunk.
    """
    w = grids.width
    manhattan = (start // w - goal // w).abs() + (start % w - goal % w).abs()
    order = manhattan.argsort()
    paths, moves, workspace = [], [], []
    for i in range(0, start.shape[0], chunk):
        sel = order[i : i + chunk]
        p, d = shortest_paths_packed(grids.take(sel), start[sel], goal[sel], workspace)
        paths.append(p)
        moves.append(d)
    lmax = max(p.shape[1] for p in paths)
    out_paths = torch.empty(start.shape[0], lmax, dtype=torch.int64, device=start.device)
    out_moves = torch.empty(start.shape[0], dtype=torch.int64, device=start.device)
    out_paths[order] = torch.cat([_pad_to(p, lmax) for p in paths])
    out_moves[order] = torch.cat(moves)
    return out_paths, out_moves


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
    wave_bytes: int = 96 * 2**20,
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
    if height is None or width is None:
        raise ValueError("generate_worlds needs height and width, or a fixed_map")
    n_cells = height * width
    need = 2 + 2 * num_obstacles  # goal, start, obstacle starts and goals, all distinct

    blocked = torch.zeros(count, height, width, dtype=torch.bool, device=device)
    goal = torch.zeros(count, dtype=torch.int64, device=device)
    goal_dist = torch.zeros(count, height, width, dtype=dist_dtype(height, width), device=device)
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
        dist = goal_distances(maps, g)  # one full BFS from the goal: its component and distances
        ok = (dist >= 0).view(n, -1).sum(1) >= need
        blocked[todo] = maps
        goal[todo] = g
        goal_dist[todo] = dist
        todo = todo[~ok]
        if todo.numel() == 0:
            break
    else:
        raise ValueError(
            f"cannot place start, goal and {num_obstacles} moving obstacles: after {MAX_ATTEMPTS} draws the "
            f"map (H={height}, W={width}, static density={density}) still has no connected free area of "
            f"{need} cells; lower map.static_density or env.dynamic_density, or use a larger map"
        )

    allowed = (goal_dist >= 0).view(count, n_cells)  # the goal's connected component
    allowed.scatter_(1, goal.unsqueeze(1), False)
    cells = _sample_cells(allowed, need - 1, generator)  # (P, 1 + 2K)
    start = cells[:, 0]
    ob_start = cells[:, 1 : 1 + num_obstacles]
    ob_goal = cells[:, 1 + num_obstacles :]

    grids = PackedGrids.from_free(~blocked)  # packed once, shared by the robot's and obstacles' searches
    # Stored BFS waves cost about (H + W) * 2 * (H + 2) * Wd * 8 bytes per search: bound them per chunk.
    per_search = 2 * (height + width + 4) * (height + 2) * grids.words.shape[-1] * 8
    chunk = max(1, wave_bytes // per_search)
    path, path_len = _paths_chunked(grids, start, goal, chunk)

    k = num_obstacles
    if k:
        routes, moves = _paths_chunked(grids.repeat_each(k), ob_start.reshape(-1), ob_goal.reshape(-1), chunk)
        routes = routes.view(count, k, -1)
        route_len = (moves + 1).view(count, k)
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
        goal_dist=goal_dist,
    )


def make_world(
    blocked: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    routes: list[list[tuple[int, int]]] | tuple = (),
    path: list[tuple[int, int]] | None = None,
) -> Worlds:
    """One hand-built world (P = 1): a map, the robot's start and goal, and obstacle routes.

    The guidance is ``path`` if given, else the A* path. Each route is a list of 4-adjacent free
    (row, col) cells, at least two; its obstacle starts on the first cell. Raises ``ValueError`` for
    an unsolvable start/goal or a broken route.
    """
    grid = np.asarray(blocked, dtype=bool)
    h, w = grid.shape
    if path is None:
        path = astar(grid, start, goal)
        if path is None:
            raise ValueError(f"no path from start {start} to goal {goal}")
    for name, cells in [("guidance", path), *[(f"route {i}", r) for i, r in enumerate(routes)]]:
        if len(cells) < (1 if name == "guidance" else 2):
            raise ValueError(f"{name} is too short: {cells}")
        for (r0, c0), (r1, c1) in zip(cells[:-1], cells[1:], strict=True):
            if abs(r0 - r1) + abs(c0 - c1) != 1:
                raise ValueError(f"{name}: cells {(r0, c0)} and {(r1, c1)} are not 4-adjacent")
        for r, c in cells:
            if not (0 <= r < h and 0 <= c < w) or grid[r, c]:
                raise ValueError(f"{name}: cell {(r, c)} is outside the map or blocked")

    def flat(cells):
        return torch.tensor([r * w + c for r, c in cells], dtype=torch.int64)

    blocked_t = torch.as_tensor(grid).unsqueeze(0)
    goal_t = torch.tensor([goal[0] * w + goal[1]])
    rmax = max((len(r) for r in routes), default=2)
    route_t = (
        torch.stack([_pad_to(flat(r), rmax) for r in routes])
        if routes
        else torch.zeros(0, 2, dtype=torch.int64)
    )
    return Worlds(
        blocked=blocked_t,
        start=torch.tensor([start[0] * w + start[1]]),
        goal=goal_t,
        path=flat(path).unsqueeze(0),
        path_len=torch.tensor([len(path) - 1]),
        routes=route_t.unsqueeze(0),
        route_len=torch.tensor([[len(r) for r in routes]], dtype=torch.int64).view(1, len(routes)),
        goal_dist=goal_distances(blocked_t, goal_t),
    )
