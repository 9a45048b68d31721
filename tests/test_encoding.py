"""The pool's encoding (built with the pool) stays in step with its worlds across pool switches."""

from __future__ import annotations

import torch

import hybridnav
from hybridnav.env.encoding import BLOCKED, encode_worlds


def _expected_grid(worlds, half):
    p, h, w = worlds.blocked.shape
    inner = worlds.path_index().view(p, h, w).masked_fill(worlds.blocked, BLOCKED)
    grid = torch.full((p, h + 2 * half, w + 2 * half), BLOCKED, dtype=torch.int64)
    grid[:, half : half + h, half : half + w] = inner
    return grid


def test_encoding_matches_the_worlds_after_pool_switches():
    env = hybridnav.make_env(["env=dynamic", "map.pool_size=24", "guidance.replan=true"], num_envs=12)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    first = env.pool.generation
    switches = 0
    for _ in range(120):
        td["action"] = torch.randint(0, 5, (12,), generator=gen)
        _, td = env.step_and_maybe_reset(td)
        if env.pool.generation != first:
            first, switches = env.pool.generation, switches + 1
            enc, worlds = env.pool.encoding, env.pool.worlds  # the lazily built concatenation
            assert len(enc) == len(worlds) == env.pool.size + 12  # the pool, then the in-flight copies
            assert torch.equal(enc.grid.to(torch.int64), _expected_grid(worlds, env.half))
            assert torch.equal(enc.routes[..., : worlds.routes.shape[2]].to(torch.int64), worlds.routes)
            assert torch.equal(enc.start, worlds.start) and torch.equal(enc.route_len, worlds.route_len)
            ref = encode_worlds(worlds, env.half, replan=True)  # encoding the concatenation directly
            assert torch.equal(enc.dist, ref.dist) and torch.equal(enc.step, ref.step)
            assert torch.equal(enc.start_dist, ref.start_dist)
            # every in-flight episode still sees its own world: its robot is on its world's free cells
            wid = env.state().world_id
            cells = env.state().cell
            assert not worlds.blocked.view(len(worlds), -1)[wid, cells].any()
    assert switches >= 3
    env.close()
