"""Worlds: everything about an episode that can be decided before it starts, generated in bulk.

A world is a static map, the robot's start and goal, its A* guidance P_g, the goal's static distance
field (for guidance re-anchored at the robot, ``guidance.replan``), and the start, goal and route of
every moving obstacle. Worlds are generated many at a time by compiled single-grid searches
(:mod:`hybridnav.planning.grid_search`) so that resetting an environment is a copy, not a search.

All draws use the ``torch.Generator`` passed in; nothing touches global RNG state.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from numba import njit
from tensordict import tensorclass

from hybridnav.maps.cells import rc_to_cell
from hybridnav.maps.families import LATTICE_FIELDS
from hybridnav.maps.random import random_maps
from hybridnav.planning.astar import astar
from hybridnav.planning.grid_search import (
    OPEN_LIMIT,
    astar_padded,
    bfs_distances_flat,
    bfs_distances_padded,
    descend,
    mark_blocked,
    pad_grid,
    padded_rows,
    unpadded_index,
)
from hybridnav.planning.lattice import FIRST_SID, blocked_marks, lattice_route, lattice_tree, tree_array

MAX_ATTEMPTS = 64  # resampling rounds before a map is declared too small / too dense


@tensorclass
class Worlds:
    """P worlds on H x W grids with K moving-obstacle slots each, a ``tensordict`` tensorclass whose batch
    dimension is the worlds (``batch_size=[P]``). Cells are flat ``row * W + col``
    (:mod:`hybridnav.maps.cells`).

    **Inactive slots.** Worlds may hold fewer moving obstacles than K (``env.dynamic_density`` drawn
    per world from a ``[lo, hi]`` range): world i's obstacles are slots ``0 .. k_i - 1``; every slot
    after them is *inactive*, with ``route_len == 0`` and a route of parked cells ``H * W``,
    one past the map's last cell (:func:`parked_cell`). The env parks an inactive obstacle there for
    the whole episode: it is never shown, never collides and never blocks another obstacle.

    ``len(worlds)`` is P; ``worlds[idx]`` (an int, slice, bool mask or long index tensor) is a new pool of
    those worlds and ``worlds.to(device)`` moves every field (both from the tensorclass). :meth:`cat` joins
    pools whose paths or routes differ in length.
    """

    blocked: torch.Tensor  # (P, H, W) bool, static obstacles
    start: torch.Tensor  # (P,) long, robot start
    goal: torch.Tensor  # (P,) long, robot goal
    path: torch.Tensor  # (P, L) long, guidance cells start..goal, padded with the goal
    path_len: torch.Tensor  # (P,) long, number of moves on the guidance (goal index)
    routes: torch.Tensor  # (P, K, R) long, obstacle routes, padded with their last cell; H * W if inactive
    route_len: torch.Tensor  # (P, K) long, cells on each route (>= 2; 0 for an inactive slot)
    # (P, H, W) int16 (int32 when H * W >= 2**15): 4-connected moves to the goal on the static map,
    # -1 on static obstacles and cells cut off from the goal
    goal_dist: torch.Tensor

    @property
    def num_obstacles(self) -> int:
        """K, the obstacle slots of every world (active or not)."""
        return self.routes.shape[1]

    def obstacle_counts(self) -> torch.Tensor:
        """(P,) long active moving obstacles per world (the slots with a route)."""
        return (self.route_len > 0).sum(1)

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

    @staticmethod
    def cat(a: Worlds, b: Worlds) -> Worlds:
        """Concatenate two pools on the same grid size: ``torch.cat`` once paths and routes are padded to
        the longer of the two (with their last cell) and ``b``'s distances are in ``a``'s dtype."""
        lp = max(a.path.shape[1], b.path.shape[1])
        lr = max(a.routes.shape[2], b.routes.shape[2])

        def padded(w: Worlds) -> Worlds:
            dist = w.goal_dist.to(a.goal_dist.dtype)
            return w.replace(path=_pad_to(w.path, lp), routes=_pad_to(w.routes, lr), goal_dist=dist)

        return torch.cat([padded(a), padded(b)])


def parked_cell(height: int, width: int) -> int:
    """The flat cell ``H * W`` an inactive obstacle slot stands on: one past the map's last cell, on no map
    and in no field of view (every reader of obstacle cells skips cells ``>= H * W``)."""
    return height * width


def dist_dtype(height: int, width: int) -> torch.dtype:
    """The compact dtype of :attr:`Worlds.goal_dist` on H x W maps (every distance is < H * W)."""
    return torch.int16 if height * width < 2**15 else torch.int32


def _goal_distances(blocked: np.ndarray, goal: tuple[int, int]) -> torch.Tensor:
    """(H, W) goal distance field (in :func:`dist_dtype`) of map ``blocked`` (H, W) bool, -1 on static
    obstacles and cells cut off from ``goal`` (row, col)."""
    h, w = blocked.shape
    dtype = np.int16 if dist_dtype(h, w) == torch.int16 else np.int32
    dist = np.empty(h * w, dtype)
    flat = np.ascontiguousarray(blocked, dtype=np.bool_).reshape(-1)
    bfs_distances_flat(flat, h, w, rc_to_cell(goal[0], goal[1], w), dist, np.empty(h * w, np.int32))
    return torch.from_numpy(dist.reshape(h, w))


def _pad_to(x: torch.Tensor, length: int) -> torch.Tensor:
    if x.shape[-1] >= length:
        return x
    return torch.cat([x, x[..., -1:].expand(*x.shape[:-1], length - x.shape[-1])], dim=-1)


@njit(cache=True, nogil=True)
def _goals_and_fields(blocked, u_goal, h, w, unpad, goal, dist, comp, lo, hi):
    """Worlds lo..hi: the goal (the ``int(u * free)``-th free cell), its distance field and the size
    of its connected component."""
    c = h * w
    queue = np.empty(c + 4, np.int32)
    level = np.zeros(c + 2, np.int32)
    padded = np.empty((h + 2) * (w + 2), np.uint8)
    pdist = np.empty((h + 2) * (w + 2), np.uint8)
    free = np.empty(c + 1, np.int32)
    for i in range(lo, hi):
        n = 0
        for j in range(c):  # the free cells, branch-free
            free[n] = j
            n += not blocked[i, j]
        goal[i] = free[min(int(u_goal[i] * n), n - 1)]
        pad_grid(blocked[i], h, w, padded)
        comp[i] = bfs_distances_padded(padded, h, w, goal[i], dist[i], pdist, queue, level, unpad)


@njit(cache=True, nogil=True)
def _place(dist, goal, u_cells, active, cells, lo, hi):
    """Worlds lo..hi: distinct cells of the goal's component (goal excluded), a partial Fisher-Yates
    shuffle driven by ``u_cells``: robot start, then the starts and the goals of world i's
    ``active[i]`` obstacles, written as columns ``0``, ``1 ..`` and ``1 + K ..`` of ``cells``
    (1 + 2K columns); the inactive slots' columns get the parked cell ``H * W``."""
    c = dist.shape[1]
    k = (cells.shape[1] - 1) // 2
    pool = np.empty(c + 1, np.int32)
    for i in range(lo, hi):
        n = 0
        for j in range(c):  # reachable cells but the goal itself, branch-free
            pool[n] = j
            n += dist[i, j] > 0
        a = active[i]
        for j in range(1 + 2 * a):
            pick = min(j + int(u_cells[i, j] * (n - j)), n - 1)
            cell = pool[pick]
            pool[pick] = pool[j]
            pool[j] = cell
            cells[i, j if j <= a else j + k - a] = cell
        for o in range(a, k):
            cells[i, 1 + o] = c
            cells[i, 1 + k + o] = c


@njit(cache=True, nogil=True)
def _plan(
    blocked,
    dist,
    h,
    w,
    rowof,
    start,
    ob_start,
    ob_goal,
    active,
    lattice,
    path,
    routes,
    offset,
    route_len,
    lo,
    hi,
):
    """Worlds lo..hi: the guidance (descent on the goal's field from the start, padded with the goal)
    and the A* route of each of world i's ``active[i]`` obstacles, written at ``offset[i]`` of the flat
    ``routes`` (the inactive slots keep ``route_len`` 0). A perfect lattice maze (``lattice[i, 3] > 0``)
    searches each route along its tree path's corridor (:func:`lattice_route`: the same routes)."""
    c = (h + 2) * (w + 2)
    mark = np.empty(c, np.int32)
    corridor_mark = blocked_marks(h, w)
    sid = FIRST_SID
    g = np.zeros(c, np.int32)
    parent = np.zeros(c, np.int32)
    stack = np.empty(8 * c, np.int32)
    tree = tree_array(h, w)
    for i in range(lo, hi):
        n = descend(dist[i], h, w, start[i], path[i])
        for j in range(n, path.shape[1]):
            path[i, j] = path[i, n - 1]
        pos = offset[i]
        lat = lattice[i]
        maze = lat[3] > 0 and active[i] > 0
        if maze:
            lattice_tree(blocked[i], w, lat, tree)
        elif active[i]:
            mark_blocked(blocked[i], h, w, mark)
        for o in range(active[i]):
            if maze:
                if sid < 1:  # every id used: a fresh, all-blocked mark array
                    corridor_mark[:] = OPEN_LIMIT
                    sid = FIRST_SID
                route_len[i, o] = lattice_route(
                    corridor_mark,
                    rowof,
                    h,
                    w,
                    lat,
                    tree,
                    ob_start[i, o],
                    ob_goal[i, o],
                    sid,
                    g,
                    parent,
                    stack,
                    routes[pos:],
                )
                sid -= 1
            else:
                route_len[i, o] = astar_padded(
                    mark, rowof, h, w, ob_start[i, o], ob_goal[i, o], o, g, parent, stack, routes[pos:]
                )
            pos += route_len[i, o]


@njit(cache=True, nogil=True)
def _pad_routes(flat, offset, route_len, parked, out, lo, hi):
    """Copy the flat routes of worlds lo..hi into ``out`` (P, K, R), padded with each last cell; an
    inactive slot (``route_len`` 0) is all ``parked``."""
    k = out.shape[1]
    for i in range(lo, hi):
        pos = offset[i]
        for o in range(k):
            n = route_len[i, o]
            row = out[i, o]
            if n == 0:
                row[:] = parked
                continue
            row[:n] = flat[pos : pos + n]  # slice copies and fills: vectorised stores
            row[n:] = flat[pos + n - 1]
            pos += n


MIN_WORLDS_PER_THREAD = 32  # below this a thread's start and hand-over cost more than its share


class _Threads:
    """The threads one :func:`generate_worlds` call splits its kernels' worlds over (the kernels drop the
    GIL): one executor for all its kernels, none when a call has too few worlds to share out."""

    def __init__(self, workers: int, count: int):
        self.workers = max(1, min(workers, count // MIN_WORLDS_PER_THREAD))
        self._pool = (
            ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="hybridnav-gen")
            if self.workers > 1
            else None
        )

    def split(self, kernel, n: int, *args) -> None:
        """Run ``kernel(*args, lo, hi)`` over worlds ``0..n`` in equal slices, one per thread."""
        workers = min(self.workers, max(1, n // MIN_WORLDS_PER_THREAD))
        if self._pool is None or workers == 1:
            kernel(*args, 0, n)
            return
        bounds = np.linspace(0, n, workers + 1).astype(np.int64)
        jobs = [
            self._pool.submit(kernel, *args, int(a), int(b))
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        ]
        for job in jobs:
            job.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)


def _uniform(generator: torch.Generator, *shape: int) -> np.ndarray:
    return torch.rand(*shape, generator=generator, dtype=torch.float64, device=generator.device).cpu().numpy()


def _too_small(num_obstacles: int, need: int, height: int, width: int, density: float) -> ValueError:
    return ValueError(
        f"cannot place start, goal and {num_obstacles} moving obstacles: after {MAX_ATTEMPTS} draws the "
        f"map (H={height}, W={width}, static density={density}) still has no connected free area of "
        f"{need} cells; lower map.static_density or env.dynamic_density, or use a larger map"
    )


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
    workers: int = 1,
    sampler: Callable[[int, torch.Generator], np.ndarray] | None = None,
    obstacle_density: tuple[float, float] | None = None,
) -> Worlds:
    """Generate ``count`` solvable worlds.

    Either a fixed map (``fixed_map``, bool (H, W), True = blocked) shared by all worlds, or a new
    random map per world (``height``, ``width``, ``density``; :mod:`hybridnav.maps.random`). The goal
    is drawn uniformly among free cells; start and the obstacles' starts and goals are distinct free
    cells drawn uniformly from the goal's connected component, so every route exists. A draw whose
    component is too small is redrawn (new map for random maps, new goal for a fixed map); after
    ``MAX_ATTEMPTS`` rounds a ``ValueError`` explains that the map cannot hold the robot and its
    obstacles.

    The guidance P_g is the shortest path read off the goal's distance field from the start (first
    neighbour one move closer, in the order up, down, left, right); each obstacle's route is an A*
    shortest path from its start to its goal.

    The searches are compiled single-grid kernels (:mod:`hybridnav.planning.grid_search`) run on the
    CPU; the result is moved to ``device``.

    Args:
        workers: threads the searches split the worlds over (the kernels release the GIL).
        sampler: draws the maps instead of the random maps of ``density``: called as
            ``sampler(n, generator)`` for each round of draws, it returns (n, H, W) bool maps
            (a :class:`hybridnav.maps.families.MapSampler`: structured families, density ranges).
            A sampler with a ``draw`` method (``MapSampler.draw``) also gives each perfect maze's
            lattice, and that maze's routes are searched along their tree path's corridor
            (:mod:`hybridnav.planning.lattice`), the same routes in a fraction of the time.
        obstacle_density: ``(lo, hi)``: each world draws its moving-obstacle density ``d`` uniformly in
            ``[lo, hi]`` (one draw per world from ``generator``, before the maps) and has
            ``k = round(d * H * W)`` obstacles, in slots ``0 .. k - 1`` of the ``num_obstacles`` slots
            (at least ``round(hi * H * W)``); the other slots are inactive (see :class:`Worlds`).
            None: every world has ``num_obstacles``.
    """
    device = torch.device(device)
    if fixed_map is not None:
        fixed = np.ascontiguousarray(torch.as_tensor(np.asarray(fixed_map)).cpu().numpy(), dtype=np.bool_)
        height, width = fixed.shape
    if height is None or width is None:
        raise ValueError("generate_worlds needs height and width, or a fixed_map")
    n_cells = height * width
    k = num_obstacles
    if obstacle_density is None:
        active = np.full(count, k, dtype=np.int64)
    else:
        lo, hi = obstacle_density
        if round(hi * height * width) > k:
            raise ValueError(
                f"generate_worlds: {k} obstacle slots cannot hold round({hi} * {height} * {width}) "
                f"obstacles (obstacle_density={obstacle_density})"
            )
        drawn = lo + (hi - lo) * _uniform(generator, count)
        # np.rint rounds half to even, as round() does for the scalar count; d <= hi keeps it <= k
        active = np.minimum(np.rint(drawn * height * width).astype(np.int64), k)
    need = 2 + 2 * active  # (count,) goal, start, obstacle starts and goals, all distinct
    ddtype = np.int16 if dist_dtype(height, width) == torch.int16 else np.int32

    threads = _Threads(workers, count)  # one executor for every kernel of this call
    try:
        blocked = goal = dist = None
        unpad = unpadded_index(height, width)
        todo = np.arange(count)
        for _attempt in range(MAX_ATTEMPTS):
            n = todo.size
            lat = None
            if fixed_map is not None:
                maps = np.broadcast_to(fixed.reshape(1, -1), (n, n_cells)).copy()
            elif sampler is not None:
                if hasattr(sampler, "draw"):  # a MapSampler: its perfect mazes come with their lattice
                    maps, lat = sampler.draw(n, generator)
                else:
                    maps, lat = sampler(n, generator), None
                maps = np.ascontiguousarray(maps, dtype=np.bool_).reshape(n, n_cells)
            else:
                maps = random_maps(n, height, width, density, generator).reshape(n, n_cells)
            if not maps.size or (n and bool(maps.all(1).any())):
                raise ValueError(f"map has no free cell (H={height}, W={width}, static density={density})")
            g, d, sizes = np.zeros(n, np.int64), np.empty((n, n_cells), ddtype), np.zeros(n, np.int64)
            threads.split(
                _goals_and_fields, n, maps, _uniform(generator, n), height, width, unpad, g, d, sizes
            )
            if lat is None:
                lat = np.zeros((n, LATTICE_FIELDS), dtype=np.int64)
            if blocked is None:  # the first round draws every world: its arrays are the result
                blocked, goal, dist, lattice = maps, g, d, lat
            else:  # redraws of the worlds whose goal's component was too small
                blocked[todo], goal[todo], dist[todo], lattice[todo] = maps, g, d, lat
            todo = todo[sizes < need[todo]]
            if todo.size == 0:
                break
        else:
            raise _too_small(int(active[todo].max()), int(need[todo].max()), height, width, density)

        cells = np.empty((count, 1 + 2 * k), dtype=np.int64)
        threads.split(_place, count, dist, goal, _uniform(generator, count, 1 + 2 * k), active, cells)
        start, ob_start, ob_goal = cells[:, 0], cells[:, 1 : 1 + k], cells[:, 1 + k :]
        rows = np.arange(count)
        path_len = dist[rows, start].astype(np.int64)
        # Routes are at most as long as the detour through the robot's goal: a bound known before searching.
        on = np.arange(k) < active[:, None]  # (count, K) active slots (the others hold the parked cell)
        s_cell, g_cell = np.where(on, ob_start, 0), np.where(on, ob_goal, 0)
        detour = dist[rows[:, None], s_cell].astype(np.int64) + dist[rows[:, None], g_cell] + 1
        bound = np.where(on, detour, 0).sum(1)
        offset = np.zeros(count, dtype=np.int64)
        np.cumsum(bound[:-1], out=offset[1:])
        flat = np.empty(int(bound.sum()) + 1, dtype=np.int32)  # scratch: half the bytes of int64 to touch
        path = np.empty((count, int(path_len.max()) + 1), dtype=np.int64)
        route_len = np.zeros((count, k), dtype=np.int64)
        args = (
            blocked,
            dist,
            height,
            width,
            padded_rows(height, width),
            start,
            ob_start,
            ob_goal,
            active,
            lattice,
            path,
            flat,
            offset,
            route_len,
        )
        threads.split(_plan, count, *args)
        routes = np.empty((count, k, max(int(route_len.max()), 2) if k else 2), dtype=np.int64)
        if k:
            threads.split(_pad_routes, count, flat, offset, route_len, parked_cell(height, width), routes)
    finally:
        threads.close()

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(x).to(device)

    return Worlds(
        blocked=t(blocked.reshape(count, height, width)),
        start=t(start.copy()),
        goal=t(goal),
        path=t(path),
        path_len=t(path_len),
        routes=t(routes),
        route_len=t(route_len),
        goal_dist=t(dist.reshape(count, height, width)),
        batch_size=[count],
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
        return torch.tensor([rc_to_cell(r, c, w) for r, c in cells], dtype=torch.int64)

    blocked_t = torch.as_tensor(grid).unsqueeze(0)
    goal_t = torch.tensor([rc_to_cell(goal[0], goal[1], w)])
    rmax = max((len(r) for r in routes), default=2)
    route_t = (
        torch.stack([_pad_to(flat(r), rmax) for r in routes])
        if routes
        else torch.zeros(0, 2, dtype=torch.int64)
    )
    return Worlds(
        blocked=blocked_t,
        start=torch.tensor([rc_to_cell(start[0], start[1], w)]),
        goal=goal_t,
        path=flat(path).unsqueeze(0),
        path_len=torch.tensor([len(path) - 1]),
        routes=route_t.unsqueeze(0),
        route_len=torch.tensor([[len(r) for r in routes]], dtype=torch.int64).view(1, len(routes)),
        goal_dist=_goal_distances(grid, goal).unsqueeze(0),
        batch_size=[1],
    )
