"""A* against brute-force BFS on random and real (MovingAI) grids, plus input validation."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import pytest

from hybridnav.maps import load_movingai, parse_ascii_map
from hybridnav.planning import astar, bfs_distances

MAP_NAMES = [
    "den312d.map",
    "empty-48-48.map",
    "maze-32-32-2.map",
    "random-32-32-20.map",
    "random-64-64-10.map",
    "random-64-64-20.map",
    "room-64-64-8.map",
    "warehouse-10-20-10-2-1.map",
]


def movingai_dir() -> Path:
    """The eight MovingAI maps shipped in the repository (``data/movingai``)."""
    return Path(__file__).resolve().parents[1] / "data" / "movingai"


def naive_bfs(blocked: np.ndarray, source: tuple[int, int]) -> dict[tuple[int, int], int]:
    """Independent, deliberately simple BFS over (row, col) tuples with explicit bounds checks."""
    h, w = blocked.shape
    dist = {source: 0}
    queue = deque([source])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= nr < h and 0 <= nc < w and not blocked[nr, nc] and (nr, nc) not in dist:
                dist[(nr, nc)] = dist[(r, c)] + 1
                queue.append((nr, nc))
    return dist


def check_path(blocked: np.ndarray, start, goal, path, expected_dist: int | None) -> None:
    if expected_dist is None:
        assert path is None, f"expected no path {start}->{goal}, got {path}"
        return
    assert path is not None, f"expected a path of {expected_dist} steps {start}->{goal}, got None"
    assert len(path) == expected_dist + 1
    assert path[0] == tuple(start)
    assert path[-1] == tuple(goal)
    h, w = blocked.shape
    for r, c in path:
        assert isinstance(r, int) and isinstance(c, int)
        assert 0 <= r < h and 0 <= c < w
        assert not blocked[r, c], f"path crosses blocked cell {(r, c)}"
    for (r0, c0), (r1, c1) in zip(path, path[1:], strict=False):
        assert abs(r0 - r1) + abs(c0 - c1) == 1, f"non-adjacent step {(r0, c0)}->{(r1, c1)}"
    assert len(set(path)) == len(path)


# ---------------------------------------------------------------------------------------------
# Random grids vs BFS


def _random_cases(seed: int, n_grids: int):
    rng = np.random.default_rng(seed)
    for _ in range(n_grids):
        h = int(rng.integers(1, 21))
        w = int(rng.integers(1, 31))
        density = float(rng.choice([0.0, rng.uniform(0.0, 0.5), 0.3, 0.4, 0.5]))
        blocked = rng.random((h, w)) < density
        free = np.argwhere(~blocked)
        if len(free) == 0:
            blocked[rng.integers(h), rng.integers(w)] = False
            free = np.argwhere(~blocked)
        yield blocked, free, rng


def test_astar_matches_bfs_on_random_grids():
    n_grids = 500
    n_pairs = 0
    n_unreachable = 0
    n_trivial = 0
    sizes = set()
    for blocked, free, rng in _random_cases(seed=12345, n_grids=n_grids):
        sizes.add(blocked.shape)
        for _ in range(4):
            start = tuple(int(x) for x in free[rng.integers(len(free))])
            goal = tuple(int(x) for x in free[rng.integers(len(free))])
            ref = naive_bfs(blocked, start)
            dist = bfs_distances(blocked, start)
            # bfs_distances agrees with the naive BFS everywhere.
            assert dist.dtype == np.int32 and dist.shape == blocked.shape
            expected_grid = np.full(blocked.shape, -1, dtype=np.int32)
            for (r, c), d in ref.items():
                expected_grid[r, c] = d
            np.testing.assert_array_equal(dist, expected_grid)

            expected = ref.get(goal)
            path = astar(blocked, start, goal)
            check_path(blocked, start, goal, path, expected)
            n_pairs += 1
            n_unreachable += expected is None
            n_trivial += start == goal
    assert n_pairs == 4 * n_grids
    # The sample must really exercise the no-path branch and varied sizes.
    assert n_unreachable >= 100, n_unreachable
    assert n_trivial >= 10, n_trivial
    assert len(sizes) >= 200
    assert (1, 1) in sizes or any(h == 1 or w == 1 for h, w in sizes)


def test_astar_all_goals_on_some_grids():
    """Every free goal cell of a handful of grids, against bfs_distances."""
    rng = np.random.default_rng(7)
    for density in (0.0, 0.2, 0.35, 0.5):
        blocked = rng.random((12, 17)) < density
        free = [tuple(int(x) for x in p) for p in np.argwhere(~blocked)]
        start = free[0]
        dist = bfs_distances(blocked, start)
        for goal in free:
            d = int(dist[goal])
            check_path(blocked, start, goal, astar(blocked, start, goal), None if d < 0 else d)


def test_one_by_one_and_thin_grids():
    assert astar(np.zeros((1, 1), bool), (0, 0), (0, 0)) == [(0, 0)]
    assert astar(np.zeros((1, 5), bool), (0, 0), (0, 4)) == [(0, c) for c in range(5)]
    assert astar(np.zeros((4, 1), bool), (3, 0), (0, 0)) == [(r, 0) for r in (3, 2, 1, 0)]
    assert astar(np.array([[0, 1, 0]], bool), (0, 0), (0, 2)) is None
    np.testing.assert_array_equal(bfs_distances(np.zeros((1, 1), bool), (0, 0)), [[0]])


def test_ascii_maze_detour_and_no_path():
    blocked, m = parse_ascii_map(
        """
        S.#....
        .##.##.
        ...#..G
        ##.#.#.
        .......
        """
    )
    path = astar(blocked, m["S"], m["G"])
    # S down, along the bottom, then up through column 4 to G: 2 + 2 + 2 + 2 + 2 + 2 = 12 steps.
    assert int(bfs_distances(blocked, m["S"])[m["G"]]) == 12
    check_path(blocked, m["S"], m["G"], path, 12)

    walled, m = parse_ascii_map(
        """
        A..#...
        ...#.B.
        ...#...
        """
    )
    assert astar(walled, m["A"], m["B"]) is None
    assert bfs_distances(walled, m["A"])[m["B"]] == -1


def test_deterministic_and_accepts_array_likes():
    rng = np.random.default_rng(3)
    blocked = rng.random((20, 30)) < 0.25
    blocked[0, 0] = blocked[19, 29] = False
    p1 = astar(blocked, (0, 0), (19, 29))
    p2 = astar(blocked.copy(), (0, 0), (19, 29))
    assert p1 == p2
    # Lists, int arrays and numpy integer coordinates all work and give the same answer.
    p3 = astar(blocked.astype(np.int8).tolist(), (np.int64(0), np.int32(0)), [19, 29])
    assert p3 == p1
    # Input grid is not modified.
    before = blocked.copy()
    astar(blocked, (0, 0), (19, 29))
    bfs_distances(blocked, (0, 0))
    np.testing.assert_array_equal(blocked, before)


def test_open_grid_path_is_monotone():
    """With the larger-g tie-break on an empty grid the path never moves away from the goal."""
    path = astar(np.zeros((8, 9), bool), (1, 1), (6, 7))
    assert len(path) == 5 + 6 + 1
    for (r0, c0), (r1, c1) in zip(path, path[1:], strict=False):
        assert r1 >= r0 and c1 >= c0


# ---------------------------------------------------------------------------------------------
# Input validation


@pytest.fixture
def small_grid():
    blocked, _ = parse_ascii_map(
        """
        ..#
        ...
        """
    )
    return blocked


@pytest.mark.parametrize(
    "start, goal, match",
    [
        ((-1, 0), (1, 1), r"start \(-1, 0\) is outside the grid of shape \(2, 3\)"),
        ((2, 0), (1, 1), r"start \(2, 0\) is outside"),
        ((0, 3), (1, 1), r"start \(0, 3\) is outside"),
        ((0, 0), (5, 5), r"goal \(5, 5\) is outside"),
        ((0, 0), (0, -1), r"goal \(0, -1\) is outside"),
        ((0, 2), (1, 1), r"start \(0, 2\) is on a blocked cell"),
        ((0, 0), (0, 2), r"goal \(0, 2\) is on a blocked cell"),
        ((0,), (1, 1), r"start must be a \(row, col\) pair"),
        ((0, 0, 0), (1, 1), r"start must be a \(row, col\) pair"),
        ((0, 0), (1.5, 1), r"goal must be a \(row, col\) pair"),
        ((0, 0), None, r"goal must be a \(row, col\) pair"),
    ],
)
def test_astar_rejects_bad_cells(small_grid, start, goal, match):
    with pytest.raises(ValueError, match=match):
        astar(small_grid, start, goal)


@pytest.mark.parametrize("bad", [np.zeros(5, bool), np.zeros((2, 2, 2), bool), np.bool_(False), [[[0]]]])
def test_rejects_non_2d_grids(bad):
    with pytest.raises(ValueError, match="2-D"):
        astar(bad, (0, 0), (0, 0))
    with pytest.raises(ValueError, match="2-D"):
        bfs_distances(bad, (0, 0))


def test_empty_grid_rejects_any_cell():
    with pytest.raises(ValueError, match="outside"):
        astar(np.zeros((0, 0), bool), (0, 0), (0, 0))


def test_bfs_distances_validation_and_values(small_grid):
    with pytest.raises(ValueError, match=r"source \(0, 2\) is on a blocked cell"):
        bfs_distances(small_grid, (0, 2))
    with pytest.raises(ValueError, match=r"source \(3, 0\) is outside"):
        bfs_distances(small_grid, (3, 0))
    d = bfs_distances(small_grid, (0, 0))
    np.testing.assert_array_equal(d, [[0, 1, -1], [1, 2, 3]])
    assert d.dtype == np.int32


def test_start_equals_goal():
    blocked = np.zeros((3, 3), bool)
    assert astar(blocked, (1, 1), (1, 1)) == [(1, 1)]
    # Even when fully enclosed.
    blocked[:] = True
    blocked[1, 1] = False
    assert astar(blocked, (1, 1), (1, 1)) == [(1, 1)]


# ---------------------------------------------------------------------------------------------
# Real MovingAI maps


@pytest.mark.parametrize("name", MAP_NAMES)
def test_astar_on_movingai_maps(name):
    path = movingai_dir() / name
    blocked = load_movingai(path)
    free = np.argwhere(~blocked)
    rng = np.random.default_rng(1000 + MAP_NAMES.index(name))
    n_checked = 0
    for _ in range(4):
        start = tuple(int(x) for x in free[rng.integers(len(free))])
        dist = bfs_distances(blocked, start)
        reachable = np.argwhere(dist >= 0)
        unreachable = np.argwhere((dist < 0) & ~blocked)
        for _ in range(3):
            goal = tuple(int(x) for x in reachable[rng.integers(len(reachable))])
            check_path(blocked, start, goal, astar(blocked, start, goal), int(dist[goal]))
            n_checked += 1
        # The farthest reachable cell is a hard query.
        far = tuple(int(x) for x in np.unravel_index(int(np.argmax(dist)), dist.shape))
        check_path(blocked, start, far, astar(blocked, start, far), int(dist[far]))
        if len(unreachable):
            goal = tuple(int(x) for x in unreachable[rng.integers(len(unreachable))])
            assert astar(blocked, start, goal) is None
    assert n_checked == 12
