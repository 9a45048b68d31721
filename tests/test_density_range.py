"""``env.dynamic_density: [lo, hi]``: per-world obstacle counts, inactive slots and their invisibility."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import torch

from hybridnav.config import world_settings
from hybridnav.env import GridNavEnv
from hybridnav.experts import expert_actions
from hybridnav.rollout import run_episodes
from hybridnav.rollout.policies import AStarReplan
from hybridnav.worlds import Worlds, generate_worlds, make_world, parked_cell

from conftest import compose_cfg, settings

H = W = 12
RANGED = ["map.pool_size=32", f"map.height={H}", f"map.width={W}", "env.dynamic_density=[0.0,0.1]"]


def _digest(worlds: Worlds) -> str:
    h = hashlib.sha256()
    for name in ("blocked", "start", "goal", "routes", "route_len"):
        h.update(getattr(worlds, name).contiguous().numpy().tobytes())
    return h.hexdigest()


def test_each_world_draws_its_count_within_the_range_and_counts_vary():
    lo, hi = 0.01, 0.1
    k = round(hi * H * W)
    worlds = generate_worlds(
        200, k, torch.Generator().manual_seed(0), height=H, width=W, density=0.2, obstacle_density=(lo, hi)
    )
    counts = worlds.obstacle_counts()
    assert worlds.num_obstacles == k
    assert int(counts.min()) >= round(lo * H * W) and int(counts.max()) <= k
    assert len(set(counts.tolist())) >= 5  # they vary
    slot = torch.arange(k)
    active = slot < counts.unsqueeze(1)  # the active obstacles come first
    assert torch.equal(worlds.route_len > 0, active)
    assert bool((worlds.route_len[active] >= 2).all())
    assert bool((worlds.routes[~active] == parked_cell(H, W)).all())
    assert bool((worlds.routes[active] < H * W).all())
    # every active route is on free cells of its own world
    p = worlds.routes.shape[0]
    free = ~worlds.blocked.reshape(p, -1)
    cells = worlds.routes.clamp_max(H * W - 1)
    on_free = free.gather(1, cells.reshape(p, -1)).reshape(cells.shape)
    assert bool(on_free[active].all())


def test_ranged_worlds_are_seeded_and_deterministic():
    def gen(seed):
        g = torch.Generator().manual_seed(seed)
        return generate_worlds(32, 14, g, height=H, width=W, density=0.2, obstacle_density=(0.0, 0.1))

    assert _digest(gen(5)) == _digest(gen(5))
    assert _digest(gen(5)) != _digest(gen(6))
    a = GridNavEnv(settings(*RANGED, "seed=3"), num_envs=4)
    b = GridNavEnv(settings(*RANGED, "seed=3"), num_envs=4)
    assert _digest(a.pool.worlds) == _digest(b.pool.worlds)
    ta, tb = a.reset(), b.reset()
    for step in range(30):
        action = torch.tensor([step % 5, 3, 1, 4])
        ta = a.step(ta.set("action", action))["next"]
        tb = b.step(tb.set("action", action))["next"]
        assert torch.equal(ta["observation"], tb["observation"])
        assert torch.equal(a.state().obstacle_cells, b.state().obstacle_cells)


def test_the_env_keeps_the_largest_count_as_slots():
    env = GridNavEnv(settings(*RANGED), num_envs=2)
    assert env.num_obstacles == round(0.1 * H * W)
    counts = env.pool.worlds.obstacle_counts()
    assert int(counts.min()) >= 0 and int(counts.max()) <= env.num_obstacles
    assert len(set(counts.tolist())) > 1


def test_a_range_on_map_mix_counts_on_the_canvas():
    mix = ["map=mix", "map.height=24", "map.width=24", "map.size=[12,24]", "map.pool_size=16"]
    env = GridNavEnv(settings(*mix, "env.dynamic_density=[0.005,0.02]"), num_envs=1)
    counts = env.pool.worlds.obstacle_counts()
    assert env.num_obstacles == round(0.02 * 24 * 24)
    assert int(counts.min()) >= round(0.005 * 24 * 24) and int(counts.max()) <= env.num_obstacles


def test_a_one_value_range_is_the_number():
    assert settings("env.dynamic_density=[0.03,0.03]").env.dynamic_density == 0.03
    assert settings("env.dynamic_density=[0.0,0.05]").env.dynamic_density == (0.0, 0.05)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (
            "[0.05,0.01]",
            r"'env\.dynamic_density' must be a \[lo, hi\] range with lo <= hi, got \[0\.05, 0\.01",
        ),
        ("[0.0,1.0]", r"'env\.dynamic_density' must be a number or a \[lo, hi\] range .*\[0\.0, 1\.0\)"),
        ("[-0.1,0.1]", r"'env\.dynamic_density' must be .*got \[-0\.1, 0\.1\]"),
        ("[0.01]", r"'env\.dynamic_density' must be .*got \[0\.01\]"),
        ("[0.01,0.02,0.03]", r"'env\.dynamic_density' must be .*got \[0\.01, 0\.02, 0\.03\]"),
        ("[a,0.1]", r"'env\.dynamic_density' must be .*got \['a', 0\.1\]"),
        ("dense", r"'env\.dynamic_density' must be .*got 'dense'"),
    ],
)
def test_a_bad_range_is_a_clear_error_before_any_work(value, match):
    cfg = compose_cfg(f"env.dynamic_density={value}")
    with pytest.raises(ValueError, match=match):
        world_settings(cfg)


def _with_inactive_slot(world: Worlds, extra: int) -> Worlds:
    """``world`` with ``extra`` inactive slots appended (as a ranged pool stores them)."""
    h, w = world.blocked.shape[1:]
    r = max(world.routes.shape[2], 2)
    parked = torch.full((1, extra, r), parked_cell(h, w), dtype=torch.int64)
    routes = world.routes if world.routes.shape[2] == r else world.routes[..., :1].expand(-1, -1, r)
    return world.replace(
        routes=torch.cat([routes, parked], 1),
        route_len=torch.cat([world.route_len, torch.zeros(1, extra, dtype=torch.int64)], 1),
    )


def test_an_inactive_slot_next_to_the_robot_is_never_shown_masked_or_reached():
    # The parked cell H * W would decode to (H, 0): just below a robot on the bottom row, left of centre.
    grid = np.zeros((6, 6), dtype=bool)
    world = make_world(grid, start=(5, 1), goal=(0, 5), routes=[[(0, 0), (0, 1)]])
    shield = settings("env.action_mask=shield", "fov.size=5")
    env = GridNavEnv(shield, num_envs=1, worlds=_with_inactive_slot(world, 2))
    td = env.reset()
    st = env.state()
    assert st.obstacle_cells[0].tolist()[1:] == [36, 36]
    assert st.obstacle_active[0].tolist() == [True, False, False]
    assert st.route_len[0].tolist()[1:] == [0, 0]
    view = td["observation"][0, -2]  # robot at the centre (2, 2); the cell (H, 0) is window (3, 1)
    assert float(view[3, 1]) == 1.0  # outside the map, not a moving obstacle
    assert not bool((view == env.moving_value).any())  # the active obstacle is out of view
    assert bool(td["action_mask"][0, 2])  # left, next to (H, 0), stays allowed
    assert not bool(env.window_obstacle_reach().any())
    for _ in range(10):  # idle: the parked obstacles never move onto the map
        td = env.step(td.set("action", torch.tensor([4])))["next"]
        assert env.state().obstacle_cells[0].tolist()[1:] == [36, 36]
        assert not bool(td["collision"].any())


@pytest.mark.parametrize("mask", ["shield", "static"])
def test_a_world_plays_exactly_as_without_its_inactive_slots(mask):
    """Worlds of a ranged pool against the same worlds with their inactive slots dropped: the same
    observations, rewards, dones, masks, expert decisions and active obstacles, step by step (p_wait 0:
    a blocked obstacle always reverses, so the obstacles' draws, K per step, do not matter)."""
    over = ["env.p_wait=0.0", f"env.action_mask={mask}", "env.collision_ends_episode=false"]
    over.append("env.max_steps=40")
    pool = GridNavEnv(settings(*RANGED, "map.static_density=0.1"), num_envs=1).pool.worlds
    counts = pool.obstacle_counts()
    chosen = [int(i) for i in torch.nonzero((counts > 0) & (counts < pool.num_obstacles)).squeeze(1)[:2]]
    assert chosen
    rng = np.random.default_rng(0)
    for i in chosen:
        k = int(counts[i])
        full = pool[i : i + 1]
        trimmed = full.replace(routes=full.routes[:, :k], route_len=full.route_len[:, :k])
        a = GridNavEnv(settings(*over), num_envs=1, worlds=full)
        b = GridNavEnv(settings(*over), num_envs=1, worlds=trimmed)
        ta, tb = a.reset(), b.reset()
        for _ in range(40):
            assert torch.equal(ta["observation"], tb["observation"])
            assert torch.equal(ta["action_mask"], tb["action_mask"])
            assert torch.equal(a.window_obstacle_reach(), b.window_obstacle_reach())
            assert torch.equal(expert_actions("goal_replan", a, ta), expert_actions("goal_replan", b, tb))
            assert torch.equal(a.state().obstacle_cells[:, :k], b.state().obstacle_cells)
            action = torch.tensor([int(rng.integers(0, 5))])
            ta = a.step(ta.set("action", action))["next"]
            tb = b.step(tb.set("action", action))["next"]
            for key in ("reward", "collision", "success", "done"):
                assert torch.equal(ta[key], tb[key]), key
            if bool(ta["done"].any()):
                break


def test_recorded_episodes_hold_only_the_active_obstacles():
    env = GridNavEnv(settings(*RANGED, "env.max_steps=30"), num_envs=4)
    res = run_episodes(env, AStarReplan(), 8, record=8)
    counts = env.pool.worlds.obstacle_counts()
    for rec in res.records:
        trace = res.traces[rec.episode]
        assert trace.obstacles.shape[1] == int(counts[rec.world])
        if trace.obstacles.size:
            assert int(trace.obstacles[..., 0].max()) < H and int(trace.obstacles.min()) >= 0
