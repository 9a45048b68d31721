"""The corridor search of perfect lattice mazes (hybridnav.planning.lattice) returns A*'s routes exactly."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import torch

import hybridnav
from hybridnav.config import world_settings
from hybridnav.maps.families import FamilyParams, MapSampler, map_sampler
from hybridnav.planning.grid_search import astar_padded, mark_blocked, padded_rows
from hybridnav.planning.lattice import (
    DEPTH,
    FIRST_SID,
    blocked_marks,
    lattice_route,
    lattice_tree,
    tree_array,
)
from hybridnav.worlds import generate_worlds


def _mazes(count, corridor, size=None, seed=0, canvas=(48, 48), density=(0.0, 0.0)):
    sampler = MapSampler(
        "maze",
        canvas[0],
        canvas[1],
        density=density,
        params=FamilyParams(corridor=corridor),
        size=size,
    )
    return sampler.draw(count, torch.Generator().manual_seed(seed))


@pytest.mark.parametrize(
    "corridor, size, canvas",
    [
        ((1, 1), None, (48, 48)),
        ((2, 2), None, (48, 48)),
        ((3, 3), (20, 48), (48, 48)),
        ((1, 4), (12, 48), (48, 48)),
        ((2, 3), None, (31, 57)),
    ],
)
def test_corridor_search_returns_the_whole_map_a_star_route(corridor, size, canvas):
    maps, lattice = _mazes(12, corridor, size, seed=corridor[1], canvas=canvas)
    h, w = maps.shape[1:]
    assert (lattice[:, 3] > 0).all()
    rng = np.random.default_rng(7)
    cp = (h + 2) * (w + 2)
    rowof = padded_rows(h, w)
    whole, corridor_marks = np.empty(cp, np.int32), blocked_marks(h, w)
    g, par, stack = np.zeros(cp, np.int32), np.zeros(cp, np.int32), np.empty(8 * cp, np.int32)
    out_a, out_b = np.empty(h * w, np.int64), np.empty(h * w, np.int64)
    tree = tree_array(h, w)
    sid, gaps = FIRST_SID, 0
    for grid, lat in zip(maps, lattice, strict=True):
        flat = grid.reshape(-1)
        lattice_tree(flat, w, lat, tree)
        assert (tree[DEPTH, : lat[3] * lat[4]] >= 0).all()  # one tree spans every block
        mark_blocked(flat, h, w, whole)
        free = np.flatnonzero(~flat)
        for k in range(60):
            s, t = (int(x) for x in rng.choice(free, 2, replace=False))
            n_a = astar_padded(whole, rowof, h, w, s, t, k, g, par, stack, out_a)
            n_b = lattice_route(corridor_marks, rowof, h, w, lat, tree, s, t, sid, g, par, stack, out_b)
            sid -= 1
            assert n_a > 0
            np.testing.assert_array_equal(out_b[:n_b], out_a[:n_a])
            r, c = divmod(s - lat[0] * w - lat[1], w)
            gaps += (r % (lat[2] + 1) == lat[2]) or (c % (lat[2] + 1) == lat[2])
    assert gaps > 0  # routes that start in an opened wall are among those compared


def test_only_perfect_mazes_carry_a_lattice():
    maps, lattice = _mazes(16, (2, 2), size=(20, 48))
    y0, x0, c, ny, nx = lattice[0]
    p = c + 1
    rows, cols = np.nonzero(~maps[0])
    r, q = rows - y0, cols - x0
    # every free cell lies in a block or in the wall between two blocks, never on a wall crossing
    assert (r >= 0).all() and (q >= 0).all() and (r < ny * p).all() and (q < nx * p).all()
    assert not ((r % p == c) & (q % p == c)).any()
    _, cluttered = _mazes(16, (2, 2), density=(0.01, 0.02))
    assert (cluttered == 0).all()
    for kind in ("rooms", "warehouse", "random"):
        m = world_settings(hybridnav.compose([f"map={kind}", "map.size=[30,40]"])).map
        assert (map_sampler(m).draw(8, torch.Generator().manual_seed(0))[1] == 0).all()
    sampler = map_sampler(world_settings(hybridnav.compose(["map=maze"])).map)
    drawn, _ = sampler.draw(8, torch.Generator().manual_seed(3))
    np.testing.assert_array_equal(drawn, sampler(8, torch.Generator().manual_seed(3)))


@pytest.mark.parametrize(
    "overrides, sha256",
    [
        (["map=maze"], "689c67c14caa3c4ae309ce96a1545be98cd1551606ae27e5d52d8ee3e3caa46e"),
        (["map=mix"], "20857f841be454d822bd06dc92c4530ebbf6caca8980c702993fcf9e89c6a62b"),
        (
            ["map=maze", "map.layout.corridor=[1,4]", "map.size=[20,50]"],
            "bdfdf5038adca87f0bf387295db5c64d3a37d7a1b2ee7aa766fb5e3c90ae9733",
        ),
    ],
)
def test_maze_worlds_and_their_routes_are_pinned(overrides, sha256):
    # Digests of worlds searched on the whole map: the corridor search must reproduce every route.
    m = world_settings(hybridnav.compose(overrides)).map
    worlds = generate_worlds(
        200, 25, torch.Generator().manual_seed(3), height=m.height, width=m.width, sampler=map_sampler(m)
    )
    digest = hashlib.sha256()
    for name in ("blocked", "start", "goal", "path", "routes", "route_len"):
        digest.update(getattr(worlds, name).contiguous().numpy().tobytes())
    assert digest.hexdigest() == sha256
