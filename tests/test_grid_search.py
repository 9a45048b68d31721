"""The compiled single-grid searches and the numba world generator against the reference planners."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridnav.maps import parse_ascii_map
from hybridnav.maps.random import num_blocked, random_maps
from hybridnav.planning import astar, bfs_distances
from hybridnav.planning.grid_search import astar_path, bfs_distances_flat, descend
from hybridnav.worlds import _Threads, generate_worlds


def _maps(count, h, w, density, seed):
    return random_maps(count, h, w, density, torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("h, w, density", [(1, 9, 0.0), (9, 1, 0.2), (17, 23, 0.3), (40, 40, 0.35)])
def test_bfs_matches_the_reference_distances(h, w, density):
    rng = np.random.default_rng(h * w)
    for grid in _maps(6, h, w, density, seed=h + w):
        free = np.flatnonzero(~grid.reshape(-1))
        src = int(rng.choice(free))
        dist = np.empty(h * w, np.int16)
        queue = np.empty(h * w, np.int32)
        count = bfs_distances_flat(grid.reshape(-1), h, w, src, dist, queue)
        ref = np.asarray(bfs_distances(grid, divmod(src, w))).reshape(-1)
        np.testing.assert_array_equal(dist, ref)
        assert count == int((ref >= 0).sum())


def _valid_path(grid, cells, start, goal):
    h, w = grid.shape
    rc = np.array([divmod(int(c), w) for c in cells])
    assert tuple(rc[0]) == start and tuple(rc[-1]) == goal
    assert not grid[rc[:, 0], rc[:, 1]].any()
    assert (np.abs(np.diff(rc, axis=0)).sum(1) == 1).all()


@pytest.mark.parametrize(
    "h, w, density, some_unreachable", [(12, 31, 0.25, False), (50, 50, 0.2, False), (33, 20, 0.42, True)]
)
def test_astar_finds_shortest_paths_and_reports_none(h, w, density, some_unreachable):
    rng = np.random.default_rng(7)
    checked = unreachable = 0
    for grid in _maps(5, h, w, density, seed=3):
        free = np.flatnonzero(~grid.reshape(-1))
        for _ in range(60):
            a, b = (divmod(int(c), w) for c in rng.choice(free, 2))
            ref = astar(grid, a, b)
            got = astar_path(grid, a, b)
            if ref is None:
                assert got is None
                unreachable += 1
                continue
            assert len(got) == len(ref)
            _valid_path(grid, [r * w + c for r, c in got], a, b)
            checked += 1
    assert checked >= 30
    if some_unreachable:  # at density 0.45 both outcomes are exercised
        assert unreachable >= 10


def test_astar_trivial_and_blocked_endpoints():
    grid, _ = parse_ascii_map(
        """
        ..@
        .@.
        """
    )
    assert astar_path(grid, (0, 0), (0, 0)) == [(0, 0)]
    assert astar_path(grid, (0, 0), (1, 2)) is None  # cut off
    assert astar_path(grid, (0, 0), (0, 2)) is None  # blocked goal


def _reference_descent(dist, start):
    """The guidance rule spelled out: from ``start`` (row, col), step to the first neighbour in the order
    up, down, left, right that is one move closer on the field ``dist`` (H, W), until the source."""
    h, w = dist.shape
    r, c = start
    cells = [r * w + c]
    while dist[r, c] > 0:
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and dist[nr, nc] == dist[r, c] - 1:
                r, c = nr, nc
                break
        cells.append(r * w + c)
    return cells


def test_descent_takes_the_first_closer_neighbour_up_down_left_right():
    """Guidance read off the goal's field is cell for cell the spelled-out rule's path, a shortest path."""
    h, w = 30, 37
    maps = _maps(16, h, w, 0.25, seed=11)
    rng = np.random.default_rng(0)
    checked = 0
    for grid in maps:
        free = np.flatnonzero(~grid.reshape(-1))
        goal, start = (int(c) for c in rng.choice(free, 2, replace=False))
        ref_dist = np.asarray(bfs_distances(grid, divmod(goal, w)))
        if ref_dist.reshape(-1)[start] < 0:
            continue
        dist = np.empty(h * w, np.int16)
        bfs_distances_flat(grid.reshape(-1), h, w, goal, dist, np.empty(h * w, np.int32))
        out = np.empty(h * w, np.int64)
        n = descend(dist, h, w, start, out)
        ref = _reference_descent(ref_dist, divmod(start, w))
        assert n == len(ref) == len(astar(grid, divmod(start, w), divmod(goal, w)))
        np.testing.assert_array_equal(out[:n], ref)
        checked += 1
    assert checked >= 10


def test_random_maps_block_exactly_and_uniformly():
    h, w, density = 6, 7, 0.3
    maps = _maps(4000, h, w, density, seed=5)
    assert (maps.reshape(4000, -1).sum(1) == num_blocked(h, w, density)).all()
    freq = maps.mean(0)  # every cell blocked with probability 13/42
    p = num_blocked(h, w, density) / (h * w)
    assert np.abs(freq - p).max() < 4 * np.sqrt(p * (1 - p) / 4000)


def _check_worlds(w, num_obstacles):
    p, h, wd = w.blocked.shape
    for i in range(p):
        grid = w.blocked[i].numpy()
        start, goal = divmod(int(w.start[i]), wd), divmod(int(w.goal[i]), wd)
        n = int(w.path_len[i]) + 1
        _valid_path(grid, w.path[i, :n].numpy(), start, goal)
        assert (w.path[i, n:] == w.goal[i]).all()  # padded with the goal
        assert n - 1 == len(astar(grid, start, goal)) - 1
        cells = [int(w.start[i]), int(w.goal[i])]
        for k in range(num_obstacles):
            m = int(w.route_len[i, k])
            route = w.routes[i, k].numpy()
            a, b = divmod(int(route[0]), wd), divmod(int(route[m - 1]), wd)
            _valid_path(grid, route[:m], a, b)
            assert (route[m:] == route[m - 1]).all()
            assert m == len(astar(grid, a, b))  # shortest
            cells += [int(route[0]), int(route[m - 1])]
        assert len(set(cells)) == len(cells) == 2 + 2 * num_obstacles  # all distinct
        dist = np.asarray(bfs_distances(grid, goal))
        np.testing.assert_array_equal(w.goal_dist[i].numpy(), dist)


def test_generated_worlds_are_valid():
    gen = torch.Generator().manual_seed(4)
    w = generate_worlds(12, 6, gen, height=21, width=26, density=0.3)
    _check_worlds(w, 6)


def test_worlds_on_a_fixed_map_and_with_threads_are_the_same_stream():
    grid = np.zeros((24, 24), bool)
    grid[5:19, 12] = True  # a wall
    one = generate_worlds(160, 5, torch.Generator().manual_seed(9), fixed_map=grid)
    assert _Threads(3, 160).workers == 3  # 160 worlds are enough to split over three threads
    three = generate_worlds(160, 5, torch.Generator().manual_seed(9), fixed_map=grid, workers=3)
    for name in ("blocked", "start", "goal", "path", "routes", "route_len", "goal_dist"):
        assert torch.equal(getattr(one, name), getattr(three, name)), name
    assert (one.blocked == torch.from_numpy(grid)).all()
    _check_worlds(one, 5)
    assert _Threads(3, 40).workers == 1  # too few worlds to share out: one thread
    other = generate_worlds(160, 5, torch.Generator().manual_seed(10), fixed_map=grid)
    assert not torch.equal(one.start, other.start)


def test_generation_errors_name_the_problem():
    gen = torch.Generator().manual_seed(0)
    with pytest.raises(ValueError, match="no connected free area of 46 cells"):
        generate_worlds(2, 22, gen, height=8, width=8, density=0.3)
