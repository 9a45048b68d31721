"""Structured map families (hybridnav.maps.families) and their worlds: structure, solvability, seeding."""

import hashlib

import numpy as np
import pytest
import torch

import hybridnav
from hybridnav.config import world_settings
from hybridnav.maps.families import FamilyParams, MapSampler, map_sampler
from hybridnav.planning.astar import astar
from hybridnav.worlds import generate_worlds


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _components(free: np.ndarray) -> int:
    """Number of 4-connected components of the free cells."""
    h, w = free.shape
    seen = np.zeros_like(free)
    count = 0
    for r0 in range(h):
        for c0 in range(w):
            if free[r0, c0] and not seen[r0, c0]:
                count += 1
                stack = [(r0, c0)]
                seen[r0, c0] = True
                while stack:
                    r, c = stack.pop()
                    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        rr, cc = r + dr, c + dc
                        if 0 <= rr < h and 0 <= cc < w and free[rr, cc] and not seen[rr, cc]:
                            seen[rr, cc] = True
                            stack.append((rr, cc))
    return count


@pytest.mark.parametrize("corridor", [1, 2, 3])
def test_a_maze_is_one_connected_tree_of_corridors_of_the_given_width(corridor):
    maps = MapSampler("maze", 41, 45, params=FamilyParams(corridor=(corridor, corridor)))(6, _gen())
    p = corridor + 1
    for m in maps:
        free = ~m
        assert _components(free) == 1
        # cells of the lattice are free blocks of corridor x corridor; wall lattice points are blocked
        ny, nx = (41 - 1) // p, (45 - 1) // p
        for a in range(ny):
            for b in range(nx):
                assert free[1 + a * p : 1 + a * p + corridor, 1 + b * p : 1 + b * p + corridor].all()
                assert m[a * p, b * p]  # wall corners are always blocked
        # no free 2x2... (corridor+1)^2 square: corridors are exactly `corridor` wide
        k = corridor + 1
        win = np.lib.stride_tricks.sliding_window_view(free, (k, k))
        assert not win.all(axis=(2, 3)).any()
        # a perfect maze: free cells = lattice cells + one opening per spanning-tree edge
        assert free.sum() == ny * nx * corridor * corridor + (ny * nx - 1) * corridor


def test_rooms_have_walls_every_k_cells_with_doors_that_connect_every_room():
    k = 8
    params = FamilyParams(room=(k, k), door=(1, 1), extra_doors=(0.0, 0.0))
    maps = MapSampler("rooms", 49, 57, params=params)(5, _gen(1))
    for m in maps:
        free = ~m
        assert _components(free) == 1
        # every free cell lies in a room interior or in a door gap of a wall line
        rows, cols = np.nonzero(free)
        on_wall = (rows % k == 0) | (cols % k == 0)
        assert ((rows % k == 0) & (cols % k == 0) & free[rows, cols]).sum() == 0  # wall crossings stay
        ny, nx = (49 - 2) // k + 1, (57 - 2) // k + 1
        # with no extra doors, the doors are exactly a spanning tree of the rooms: rooms - 1 gaps
        assert on_wall.sum() == ny * nx - 1
        for a in range(ny):
            for b in range(nx):
                assert free[a * k + 1 : min((a + 1) * k, 49), b * k + 1 : min((b + 1) * k, 57)].all()


def test_extra_doors_add_gaps_beyond_the_spanning_tree():
    base = FamilyParams(room=(6, 6), extra_doors=(0.0, 0.0))
    more = FamilyParams(room=(6, 6), extra_doors=(1.0, 1.0))
    tree = (~MapSampler("rooms", 37, 37, params=base)(4, _gen(2))).sum()
    full = (~MapSampler("rooms", 37, 37, params=more)(4, _gen(2))).sum()
    assert full > tree


def test_warehouse_shelves_are_blocks_separated_by_aisles_inside_a_free_margin():
    params = FamilyParams(shelf_length=(10, 10), shelf_depth=(2, 2), aisle=(1, 1), margin=(3, 3))
    (m,) = MapSampler("warehouse", 40, 60, params=params)(1, _gen())
    free = ~m
    assert free[:3].all() and free[-3:].all() and free[:, :3].all() and free[:, -3:].all()  # the margin
    assert _components(free) == 1
    # the first shelf block and the aisles around it
    assert m[3:5, 3:13].all()
    assert free[5, 3:13].all() and free[3:5, 13].all()
    assert m[6:8, 14:24].all()
    # shelf rows repeat every depth + aisle = 3 rows
    assert (m[3] == m[6]).all() and (m[6] == m[9]).all()


def test_clutter_blocks_the_given_share_of_free_cells():
    plain = MapSampler("warehouse", 50, 50)(8, _gen())
    cluttered = MapSampler("warehouse", 50, 50, density=(0.2, 0.2))(8, _gen())
    added = (cluttered & ~plain).sum() / (~plain).sum()
    assert 0.15 < added < 0.25


def test_a_map_size_range_puts_each_map_in_a_rectangle_and_blocks_the_rest():
    s = MapSampler("rooms", 64, 64, size=(20, 30))(32, _gen(3))
    for m in s:
        free = ~m
        rows, cols = np.nonzero(free)
        assert rows.max() - rows.min() + 1 <= 30 and cols.max() - cols.min() + 1 <= 30
    assert len({int((~m).sum()) for m in s}) > 1  # sizes differ between worlds


def test_random_maps_with_a_density_range_draw_each_maps_share():
    maps = MapSampler("random", 30, 30, density=(0.1, 0.4))(64, _gen())
    share = maps.reshape(64, -1).mean(1)
    assert share.min() >= 0.1 - 1e-9 and share.max() <= 0.4 + 1.5 / 900
    assert share.std() > 0.05


def test_the_mixture_draws_every_family_by_weight():
    s = MapSampler("mix", 40, 40, weights={"maze": 1.0, "warehouse": 1.0, "rooms": 0.0})
    maps = s(64, _gen())
    # warehouse maps keep a free border row; mazes start with a wall row
    warehouse = (~maps[:, 0, :]).all(1)
    assert 10 < warehouse.sum() < 54


def test_families_are_seeded():
    for fam in ("maze", "rooms", "warehouse", "mix"):
        s = MapSampler(fam, 33, 35, density=(0.0, 0.05), size=(20, 33), weights={"random": 1, "maze": 1})
        assert (s(4, _gen(5)) == s(4, _gen(5))).all()
        assert (s(4, _gen(5)) != s(4, _gen(6))).any()


@pytest.mark.parametrize("kind", ["maze", "rooms", "warehouse", "mix"])
def test_every_family_world_is_solvable_and_its_routes_follow_the_map(kind):
    settings = world_settings(hybridnav.compose([f"map={kind}", "map.height=40", "map.width=40"]))
    worlds = generate_worlds(24, 8, _gen(), height=40, width=40, sampler=map_sampler(settings.map), workers=2)
    for i in range(len(worlds)):
        grid = worlds.blocked[i].numpy()
        start = divmod(int(worlds.start[i]), 40)
        goal = divmod(int(worlds.goal[i]), 40)
        assert not grid[start] and not grid[goal]
        route = astar(grid, start, goal)
        assert route is not None and len(route) - 1 == int(worlds.path_len[i])
        for k in range(worlds.num_obstacles):
            cells = worlds.routes[i, k, : int(worlds.route_len[i, k])].numpy()
            assert not grid.reshape(-1)[cells].any()
            r, c = np.divmod(cells, 40)
            assert (np.abs(np.diff(r)) + np.abs(np.diff(c)) == 1).all()


def test_family_worlds_are_pinned():
    # The family worlds the committed results were scored on: a change to a family generator changes this.
    digest = hashlib.sha256()
    for kind in ("maze", "rooms", "warehouse", "mix"):
        settings = world_settings(hybridnav.compose([f"map={kind}"]))
        h, w = settings.map.height, settings.map.width
        worlds = generate_worlds(8, 5, _gen(11), height=h, width=w, sampler=map_sampler(settings.map))
        for name in ("blocked", "start", "goal", "path_len", "route_len"):
            digest.update(getattr(worlds, name).contiguous().numpy().tobytes())
    assert digest.hexdigest() == FAMILY_WORLDS_SHA256


FAMILY_WORLDS_SHA256 = "dad166758b6fdc56ae028a6007cd38f860e84454963c9bc69c818f7c81c49e38"


def test_the_families_are_hydra_options_and_reach_the_env():
    env = hybridnav.make_env(["map=maze", "map.height=21", "map.width=21", "env.dynamic_density=0.005"], 4)
    td = env.reset()
    assert td["observation"].shape == (4, 6, 15, 15)
    blocked = env.pool.worlds.blocked
    assert blocked[:, 0, :].all() and blocked[:, :, 0].all()  # the maze's outer wall


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("map.static_density=[0.3,0.1]", "map.static_density' must be a [lo, hi] range with lo <= hi"),
        ("map.static_density=[0.1,1.0]", "map.static_density' must be a number or a [lo, hi] range"),
        ("map.layout.corridor=0", "map.layout.corridor' must be an integer or a [lo, hi] range"),
        ("map.layout.room=[2,8]", "map.layout.room' must be an integer or a [lo, hi] range"),
        ("map.size=[80,90]", "map.size' must be at most the canvas side"),
    ],
)
def test_bad_family_settings_name_the_key(override, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        world_settings(hybridnav.compose(["map=rooms", override]))


def test_an_unknown_family_in_the_mixture_is_named():
    with pytest.raises(ValueError, match="config key 'map.mix.weights' must be one of .*got 'hex'"):
        world_settings({"map": {"kind": "mix", "mix": {"weights": {"hex": 1.0}}}})
