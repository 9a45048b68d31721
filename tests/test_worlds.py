"""The world pool as a tensorclass, and the one flat cell <-> (row, col) conversion."""

from __future__ import annotations

import hashlib

import numpy as np
import torch

from hybridnav.maps import cell_to_rc, load_movingai, rc_to_cell
from hybridnav.worlds import Worlds, generate_worlds, make_world

from conftest import MAPS

# sha256 of the seeded worlds of test_the_seeded_world_stream_is_pinned: the stream every eval.json
# under results/ was computed on
WORLD_STREAM_SHA256 = "ba3b674ae15f6d7ea3c45ea084071310ad607a15bb990c1a7454b3b6b2a2bf87"


def test_cell_to_rc_and_back_for_ints_arrays_and_tensors():
    assert cell_to_rc(23, 10) == (2, 3) and rc_to_cell(2, 3, 10) == 23
    cells = np.arange(0, 60, 7)
    r, c = cell_to_rc(cells, 12)
    assert r.dtype == cells.dtype and np.array_equal(rc_to_cell(r, c, 12), cells)
    t = torch.arange(0, 60, 7).view(3, -1)
    r, c = cell_to_rc(t, 12)
    assert r.shape == t.shape and r.dtype == torch.int64 and torch.equal(rc_to_cell(r, c, 12), t)
    assert torch.equal(torch.stack(cell_to_rc(torch.tensor([13]), 12), -1), torch.tensor([[1, 1]]))


def _pool(count: int, seed: int, obstacles: int = 3) -> Worlds:
    gen = torch.Generator().manual_seed(seed)
    return generate_worlds(count, obstacles, gen, height=9, width=9, density=0.2)


def test_worlds_index_move_and_concatenate_as_a_tensorclass():
    a, b = _pool(5, 0), _pool(3, 1)
    assert len(a) == 5 and a.batch_size == torch.Size([5]) and a.num_obstacles == 3
    sub = a[torch.tensor([4, 1])]
    assert isinstance(sub, Worlds) and len(sub) == 2
    assert torch.equal(sub.routes, a.routes[[4, 1]]) and torch.equal(sub.goal_dist, a.goal_dist[[4, 1]])
    assert torch.equal(a.to("cpu").path, a.path)
    both = Worlds.cat(a, b)  # paths and routes of different lengths: padded with their last cell
    assert isinstance(both, Worlds) and len(both) == 8
    lp, lr = max(a.path.shape[1], b.path.shape[1]), max(a.routes.shape[2], b.routes.shape[2])
    assert both.path.shape[1] == lp and both.routes.shape[2] == lr
    assert torch.equal(both.path[:5, : a.path.shape[1]], a.path)
    assert torch.equal(both.path[5:, : b.path.shape[1]], b.path)
    assert (both.path[5:, b.path.shape[1] :] == b.goal.unsqueeze(1)).all()
    assert torch.equal(both.path_index()[:5], a.path_index())


def test_a_hand_built_world_is_a_pool_of_one():
    blocked = np.zeros((3, 4), dtype=bool)
    blocked[0, 3] = blocked[1, 0] = True
    w = make_world(blocked, (0, 0), (2, 3), routes=[[(1, 1), (1, 2)]])
    assert len(w) == 1 and int(w.start) == 0 and int(w.goal) == rc_to_cell(2, 3, 4)
    assert w.routes[0, 0].tolist() == [5, 6] and int(w.path_len) == 5
    assert w.goal_dist.dtype == torch.int16 and w.goal_dist.shape == (1, 3, 4)
    assert w.goal_dist[0].tolist() == [[5, 4, 3, -1], [-1, 3, 2, 1], [3, 2, 1, 0]]


def test_the_seeded_world_stream_is_pinned():
    # Every eval.json under results/ scores policies on seeded worlds (eval.seed=12345): a change to
    # world generation that changes which worlds a seed gives (a different tie-break in a search, a
    # different draw order) silently changes what those numbers mean. Speed-ups must keep this digest.
    digest = hashlib.sha256()
    cases = [
        (dict(height=50, width=50, density=0.2), 25, 64, 7),  # the paper's random maps
        (dict(fixed_map=load_movingai(MAPS / "random-64-64-20.map")), 41, 8, 3),  # a real layout
    ]
    for kwargs, obstacles, count, seed in cases:
        worlds = generate_worlds(count, obstacles, torch.Generator().manual_seed(seed), **kwargs)
        for name in ("blocked", "start", "goal", "path", "path_len", "routes", "route_len", "goal_dist"):
            digest.update(getattr(worlds, name).contiguous().numpy().tobytes())
    assert digest.hexdigest() == WORLD_STREAM_SHA256, (
        "the seeded world stream changed: every eval.json under results/ was computed on the old one. "
        "If the change is intended, re-run results/evaluate_all.sh, record it in CHANGELOG.md and update "
        "WORLD_STREAM_SHA256"
    )
