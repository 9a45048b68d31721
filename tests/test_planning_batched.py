"""The batched planner against the reference A* / BFS, on random grids and the real maps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridnav.maps import load_movingai
from hybridnav.planning import astar, bfs_distances
from hybridnav.planning.batched import bfs_waves, pack, shortest_paths, unpack

from conftest import MAPS


@pytest.mark.parametrize("width", [1, 7, 62, 63, 64, 65, 130])
def test_pack_roundtrip(width):
    grid = torch.rand(3, 5, width, generator=torch.Generator().manual_seed(width)) < 0.5
    assert torch.equal(unpack(pack(grid), width), grid)


def random_problems(count, h, w, density, seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random((count, h, w)) < density
    free_cells = [np.flatnonzero(~b.reshape(-1)) for b in blocked]
    keep = [i for i, f in enumerate(free_cells) if len(f) >= 2]
    blocked = blocked[keep]
    pairs = [rng.choice(free_cells[i], 2, replace=False) for i in keep]
    return blocked, np.array(pairs)


@pytest.mark.parametrize(("h", "w", "density"), [(9, 9, 0.3), (20, 33, 0.35), (12, 70, 0.25), (30, 30, 0.1)])
def test_shortest_paths_match_astar_including_no_path(h, w, density):
    blocked, pairs = random_problems(120, h, w, density, seed=h * w)
    paths, length = shortest_paths(
        torch.as_tensor(~blocked), torch.as_tensor(pairs[:, 0]), torch.as_tensor(pairs[:, 1])
    )
    unreachable = 0
    for i in range(len(blocked)):
        s, g = divmod(int(pairs[i, 0]), w), divmod(int(pairs[i, 1]), w)
        ref = astar(blocked[i], s, g)
        if ref is None:
            unreachable += 1
            assert length[i] == 0
            continue
        n = int(length[i])
        assert n == len(ref)
        cells = paths[i, :n].numpy()
        rc = np.stack([cells // w, cells % w], 1)
        assert tuple(rc[0]) == s and tuple(rc[-1]) == g
        assert (np.abs(np.diff(rc, axis=0)).sum(1) == 1).all()
        assert not blocked[i].reshape(-1)[cells].any()
    assert unreachable > 0 or density < 0.2  # dense grids include no-path cases


def test_waves_are_bfs_distances_on_real_maps():
    for name in ("den312d.map", "warehouse-10-20-10-2-1.map", "maze-32-32-2.map"):
        grid = load_movingai(MAPS / name)
        free = np.flatnonzero(~grid.reshape(-1))
        src = int(free[len(free) // 3])
        ref = bfs_distances(grid, divmod(src, grid.shape[1]))
        waves, reached = bfs_waves(torch.as_tensor(~grid).unsqueeze(0), torch.tensor([src]))
        dist = np.full(grid.size, -1)
        for d in range(waves.shape[0]):
            dist[unpack(waves[d], grid.shape[1]).reshape(-1).numpy()] = d
        assert np.array_equal(dist.reshape(grid.shape), ref), name
        assert np.array_equal(unpack(reached, grid.shape[1])[0].numpy(), ref >= 0)
