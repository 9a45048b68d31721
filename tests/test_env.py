"""The TorchRL contract of the environment: specs, observation, seeding, resets, termination."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from hybridnav.env import GridNavEnv, make_env
from hybridnav.env.grid_env import DOWN, GOAL, IDLE, LEFT, MOVING, PATH_AHEAD, PATH_DONE, RIGHT, STATIC, UP
from hybridnav.maps import parse_ascii_map
from hybridnav.planning import astar
from hybridnav.worlds import make_world

from conftest import MAPS, compose_cfg, settings

CONFIGS = [
    [],
    ["env=static"],
    ["guidance=off"],
    ["guidance.observe=false"],
    ["guidance.reward=false"],
    ["env.collision_ends_episode=false"],
    ["fov.size=7", "fov.stack=1"],
    ["map.height=20", "map.width=30", "map.static_density=0.3", "env.dynamic_density=0.05"],
    ["map=movingai", f"map.path={MAPS / 'maze-32-32-2.map'}"],
    ["map=movingai", f"map.path={MAPS / 'warehouse-10-20-10-2-1.map'}"],
]


@pytest.mark.parametrize("overrides", CONFIGS, ids=lambda o: " ".join(o) or "default")
@pytest.mark.parametrize("num_envs", [1, 64])
def test_check_env_specs(overrides, num_envs):
    env = make_env(compose_cfg("map.pool_size=16", *overrides), num_envs=num_envs)
    check_env_specs(env, seed=0)
    assert env.batch_size == torch.Size([num_envs])
    s = env.settings.fov
    assert env.observation_spec["observation"].shape == (num_envs, 2 * s.stack, s.size, s.size)


def test_paper_defaults_give_the_paper_shapes():
    env = make_env(compose_cfg("map.pool_size=8"), num_envs=3)
    td = env.reset()
    assert td["observation"].shape == (3, 6, 15, 15)
    assert td["observation"][0].numel() == 1350
    assert env.num_obstacles == 25  # 1% of 50 x 50
    assert int(env.worlds.blocked[0].sum()) == 500  # 20% of 50 x 50
    assert env.action_spec.space.n == 5


def rollout(env, actions):
    td = env.reset()
    obs, rew = [td["observation"].clone()], []
    for a in actions:
        td["action"] = a
        out, td = env.step_and_maybe_reset(td)
        obs.append(td["observation"].clone())
        rew.append(out["next", "reward"].clone())
    return torch.stack(obs), torch.stack(rew)


def test_same_seed_same_rollout_different_seed_different():
    cfg = compose_cfg("map.pool_size=8", "map.pool_reuse=1")
    gen = torch.Generator().manual_seed(123)
    actions = [torch.randint(0, 5, (4,), generator=gen) for _ in range(60)]
    runs = []
    for seed in (7, 7, 8):
        env = make_env(cfg, num_envs=4)
        env.set_seed(seed)
        runs.append(rollout(env, actions))
    assert torch.equal(runs[0][0], runs[1][0]) and torch.equal(runs[0][1], runs[1][1])
    assert not torch.equal(runs[0][0], runs[2][0])


def test_construction_seed_comes_from_config():
    a = make_env(compose_cfg("map.pool_size=4", "seed=3"))
    b = make_env(compose_cfg("map.pool_size=4", "seed=3"))
    c = make_env(compose_cfg("map.pool_size=4", "seed=4"))
    assert torch.equal(a.worlds.blocked, b.worlds.blocked)
    assert not torch.equal(a.worlds.blocked, c.worlds.blocked)


def test_global_rng_is_untouched():
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    env = make_env(compose_cfg("map.pool_size=4"), num_envs=2)
    td = env.reset()
    for i in range(20):
        td["action"] = torch.tensor([i % 5, (i * 3) % 5])
        _, td = env.step_and_maybe_reset(td)
    env.set_seed(5)
    assert torch.equal(torch.rand(3), expected)


def test_partial_reset_leaves_other_worlds_untouched():
    env = make_env(compose_cfg("map.pool_size=16"), num_envs=6)
    td = env.reset()
    for _ in range(3):
        td["action"] = torch.full((6,), IDLE)
        td = env.step(td)["next"]
    before = {
        "pos": env.pos.clone(),
        "world": env.world_id.clone(),
        "obst": env.obstacles.cell.clone(),
        "steps": env.steps.clone(),
        "obs": td["observation"].clone(),
    }
    mask = torch.tensor([True, False, False, True, False, False]).unsqueeze(1)
    td["_reset"] = mask  # TorchRL's contract: the input holds the data of the envs not reset
    out = env.reset(td)
    keep = ~mask.squeeze(1)
    assert torch.equal(env.pos[keep], before["pos"][keep])
    assert torch.equal(env.world_id[keep], before["world"][keep])
    assert torch.equal(env.obstacles.cell[keep], before["obst"][keep])
    assert torch.equal(env.steps[keep], before["steps"][keep])
    assert torch.equal(out["observation"][keep], before["obs"][keep])
    assert (env.steps[~keep] == 0).all()
    assert not torch.equal(env.world_id[~keep], before["world"][~keep])
    # the stack of a reset env holds its first frame N_t times
    o = out["observation"][0].view(3, 2, 15, 15)
    assert torch.equal(o[0], o[1]) and torch.equal(o[1], o[2])


def test_auto_reset_runs_forever_and_reports_outcomes():
    env = make_env(compose_cfg("map.pool_size=16", "map.pool_reuse=1"), num_envs=32)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    ended = 0
    for _ in range(100):
        td["action"] = torch.randint(0, 5, (32,), generator=gen)
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
        assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])
        assert not (nxt["success"] & nxt["collision"]).any()
        assert torch.equal(nxt["terminated"], nxt["success"] | nxt["collision"])
        ended += int(nxt["done"].sum())
    assert ended > 32 * 3  # random actions collide a lot
    assert env.pool_generation >= 1  # 16 worlds used once each: the pool was regenerated


def frame(env, t=-1):
    obs = env._output()["observation"][0]
    n_t = env.settings.fov.stack
    return obs.view(n_t, 2, env.fov, env.fov)[t]


def test_observation_values_in_the_field_of_view():
    text = """
    S.#...
    ......
    ....G.
    """
    blocked, marks = parse_ascii_map(text)
    path = [(0, 0), (1, 0), (1, 1), (1, 2), (1, 3), (2, 3), (2, 4)]
    world = make_world(blocked, marks["S"], marks["G"], routes=[[(2, 0), (2, 1)]], path=path)
    env = make_env(settings("fov.size=7", "fov.stack=2", "env.p_wait=1.0"), num_envs=1, worlds=world)
    env.reset()
    f = frame(env)
    h = 3  # robot at the centre of the 7 x 7 window
    assert int((f[1] == GOAL).sum()) == 0  # goal (2, 4) out of view
    assert f[0, h - 1, h].item() == STATIC  # above the map
    assert f[0, h, h - 1].item() == STATIC  # left of the map
    assert f[0, h, h + 2].item() == STATIC  # the '#'
    assert f[0, h, h].item() == 0.0 and f[0, h + 1, h + 1].item() == 0.0  # free
    assert f[0, h + 2, h].item() == MOVING  # the obstacle at (2, 0)
    assert f[1, h, h].item() == PATH_DONE  # the start is reached
    assert f[1, h + 1, h].item() == PATH_AHEAD
    assert f[1, h + 1, h + 2].item() == PATH_AHEAD
    assert f[1, h, h + 1].item() == 0.0  # not on the path
    env.step(TensorDict({"action": torch.tensor([RIGHT])}, batch_size=[1]))  # off the path to (0, 1)
    f = frame(env)
    assert f[1, h + 2, h + 3].item() == GOAL  # goal (2, 4) is in view now
    # the older frame of the stack is the reset frame
    assert frame(env, 0)[0, h, h + 2].item() == STATIC


def test_guidance_observe_off_shows_only_the_goal():
    blocked, marks = parse_ascii_map("S..G")
    world = make_world(blocked, marks["S"], marks["G"])
    env = make_env(settings("guidance=off", "fov.size=7"), num_envs=1, worlds=world)
    env.reset()
    g = frame(env)[1]
    assert g[3, 6].item() == GOAL
    assert int((g != 0).sum()) == 1


def test_pool_worlds_are_solvable_with_optimal_guidance_and_distinct_cells():
    env = make_env(compose_cfg("map.pool_size=24", "map.height=30", "map.width=40"), num_envs=1)
    w = env.worlds
    hw = 30 * 40
    for i in range(len(w)):
        grid = w.blocked[i].numpy()
        start, goal = divmod(int(w.start[i]), 40), divmod(int(w.goal[i]), 40)
        ref = astar(grid, start, goal)
        assert ref is not None and len(ref) - 1 == int(w.path_len[i])
        cells = w.path[i, : int(w.path_len[i]) + 1]
        assert not w.blocked[i].view(-1)[cells].any()
        rc = torch.stack([cells // 40, cells % 40], 1)
        assert ((rc[1:] - rc[:-1]).abs().sum(1) == 1).all()
        firsts = w.routes[i, :, 0]
        assert len(set(firsts.tolist()) | {int(w.start[i])}) == env.num_obstacles + 1
        for k in range(env.num_obstacles):
            n = int(w.route_len[i, k])
            route = w.routes[i, k, :n]
            assert n >= 2 and not w.blocked[i].view(-1)[route].any() and (route < hw).all()
            end = divmod(int(route[-1]), 40)
            ref = astar(grid, divmod(int(route[0]), 40), end)
            assert len(ref) == n  # shortest
    assert env.num_obstacles == 12


def test_movingai_map_is_used_as_is():
    from hybridnav.maps import load_movingai

    path = MAPS / "room-64-64-8.map"
    env = make_env(compose_cfg("map=movingai", f"map.path={path}", "map.pool_size=4"), num_envs=2)
    grid = torch.as_tensor(load_movingai(path))
    assert (env.height, env.width) == grid.shape
    assert all(torch.equal(env.worlds.blocked[i], grid) for i in range(4))
    env.rollout(10, break_when_any_done=False)


def test_invalid_actions_are_rejected():
    env = make_env(compose_cfg("map.pool_size=4"), num_envs=2)
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env._step(TensorDict({"action": torch.tensor([0.0, 1.0])}, batch_size=[2]))


def test_an_a_star_follower_finishes_within_the_default_step_limit():
    """Walk every world's guidance through env.step: each episode ends at the goal, in L steps, well
    inside the default limit H * W, and never truncated."""
    n = 16
    env = make_env(compose_cfg("env=static", "map.pool_size=16", "map.prefetch=false"), num_envs=n)
    assert env.max_steps == 50 * 50
    td = env.reset()
    length = env.worlds.path_len[env.world_id].clone()  # (N,) moves on each guidance
    path = env.worlds.path[env.world_id].clone()  # (N, L + 1) flat cells
    done = torch.zeros(n, dtype=torch.bool)
    for t in range(int(length.max())):
        here, nxt = path[:, min(t, path.shape[1] - 1)], path[:, min(t + 1, path.shape[1] - 1)]
        d = nxt - here  # +-1 column, +-W row, 0 once arrived
        action = torch.full((n,), IDLE)
        action[d == -env.width], action[d == env.width] = UP, DOWN
        action[d == -1], action[d == 1] = LEFT, RIGHT
        td.set("action", action)
        out = env.step(td)["next"]
        ended = out["done"].reshape(n) & ~done
        assert bool((length[ended] == t + 1).all()) and bool(out["success"].reshape(n)[ended].all())
        assert not bool(out["truncated"].reshape(n).any())
        done |= ended
        td = out
    assert bool(done.all()) and int(length.max()) < env.max_steps


def test_num_envs_must_be_positive():
    with pytest.raises(ValueError, match="num_envs"):
        GridNavEnv(settings("map.pool_size=2"), num_envs=0)


def test_given_worlds_are_played_in_order_and_cycle():
    worlds = []
    for goal_col in range(1, 6):
        blocked, marks = parse_ascii_map("S.....")
        worlds.append(make_world(blocked, marks["S"], (0, goal_col)))
    from hybridnav.worlds import Worlds

    pool = worlds[0]
    for w in worlds[1:]:
        pool = Worlds.cat(pool, w)
    env = make_env(settings("env=static"), num_envs=2, worlds=pool)
    td = env.reset()
    seen = env.world_id.tolist()
    for _ in range(12):  # walk right: episode k ends after k + 1 steps
        td["action"] = torch.full((2,), RIGHT)
        out, td = env.step_and_maybe_reset(td)
        done = out["next", "done"].squeeze(1)
        seen += env.world_id[done].tolist()
    assert seen[:7] == [0, 1, 2, 3, 4, 0, 1]


def test_each_world_serves_pool_reuse_episodes_then_a_fresh_pool_comes():
    env = make_env(
        compose_cfg(
            "env=static", "env.max_steps=2", "map.pool_size=4", "map.pool_reuse=3", "map.prefetch=false"
        ),
        num_envs=1,
    )
    td = env.reset()
    drawn = [(env.pool_generation, int(env.world_id))]
    while len(drawn) < 13:
        td["action"] = torch.tensor([IDLE])
        out, td = env.step_and_maybe_reset(td)
        if out["next", "done"].item():
            drawn.append((env.pool_generation, int(env.world_id)))
    first = [w for g, w in drawn[:12]]
    assert all(g == 0 for g, _ in drawn[:12]) and sorted(first) == sorted([0, 1, 2, 3] * 3)
    assert sorted(first[:4]) == [0, 1, 2, 3]  # one pass over the pool at a time
    assert drawn[12][0] == 1


# ---------------------------------------------------------------- the state view and the world pool
def test_state_is_a_read_only_snapshot_of_the_env():
    import dataclasses

    env = make_env(compose_cfg("map.pool_size=8", "guidance.replan=true"), num_envs=3)
    td = env.reset()
    for _ in range(4):
        td["action"] = torch.tensor([RIGHT, DOWN, IDLE])
        _, td = env.step_and_maybe_reset(td)
    st = env.state()
    w, wid = env.worlds, env.world_id
    assert torch.equal(st.pos, env.pos) and torch.equal(st.cell, env.pos[:, 0] * env.width + env.pos[:, 1])
    assert torch.equal(st.goal, env.goal) and torch.equal(st.world_id, wid)
    assert torch.equal(st.start, w.start[wid]) and torch.equal(st.guidance, w.path[wid])
    assert torch.equal(st.path_len, env.path_len) and torch.equal(st.progress, env.progress)
    assert torch.equal(st.best_dist, env.best_dist) and torch.equal(st.steps, env.steps)
    assert torch.equal(st.obstacle_cells, env.obstacles.cell) and torch.equal(st.route_len, env.route_len)
    assert torch.equal(st.routes, w.routes[wid]) and torch.equal(st.blocked, w.blocked[wid])
    assert torch.equal(st.goal_dist, w.goal_dist[wid])
    assert st.obstacle_rc.shape == (3, env.num_obstacles, 2) and st.goal_rc.shape == (3, 2)
    assert (st.height, st.width, st.num_envs) == (env.height, env.width, 3)
    for i in range(3):
        assert (st.guidance_rc(i) == env.guidance_path(i)).all()
    # frozen, and its tensors are copies: writing into them leaves the env as it was ...
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.pos = torch.zeros(3, 2)
    before = {
        k: v.clone() for k, v in [("pos", env.pos), ("cells", env.obstacles.cell), ("prog", env.progress)]
    }
    blocked = w.blocked.clone()
    for t in (st.pos, st.cell, st.goal, st.world_id, st.progress, st.steps, st.obstacle_cells, st.guidance):
        t.fill_(0)
    st.blocked.fill_(True)
    assert torch.equal(env.pos, before["pos"]) and torch.equal(env.obstacles.cell, before["cells"])
    assert torch.equal(env.progress, before["prog"]) and torch.equal(env.worlds.blocked, blocked)
    # ... and stepping the env leaves an earlier snapshot as it was
    st = env.state()
    pos, steps = st.pos.clone(), st.steps.clone()
    td["action"] = torch.tensor([LEFT, UP, RIGHT])
    env.step(td)
    assert torch.equal(st.pos, pos) and torch.equal(st.steps, steps) and not torch.equal(env.steps, steps)


def test_outside_the_env_package_nothing_reads_env_internals():
    """Policies, experts, the runner, rendering and training read the env through state() only: no
    ``env.<internal>`` attribute is read in code outside hybridnav/env/."""
    import ast
    from pathlib import Path

    import hybridnav

    internal = {
        "pos",
        "goal",
        "progress",
        "obstacles",
        "worlds",
        "world_id",
        "path_len",
        "steps",
        "best_dist",
    }
    internal |= {"route_len", "route_base", "frames", "rng", "_grid_flat", "_routes_flat"}
    root = Path(hybridnav.__file__).parent
    hits = []
    for path in root.rglob("*.py"):
        if path.relative_to(root).parts[0] == "env":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in internal:
                if isinstance(node.value, ast.Name) and node.value.id == "env":
                    hits.append(f"{path.relative_to(root)}:{node.lineno}: env.{node.attr}")
                if isinstance(node.value, ast.Attribute) and node.value.attr == "env":
                    hits.append(f"{path.relative_to(root)}:{node.lineno}: ....env.{node.attr}")
    assert not hits, "\n".join(hits)


def test_a_prefetching_pool_is_reproducible_and_close_stops_its_thread():
    """Pools generated in the background thread come in the same seeded stream every time (the seed of a
    prefetched pool is drawn when it is submitted, not when the thread gets to it), and it is the stream
    of prefetched pools generated when needed, on one thread or several: map.prefetch_thread and
    map.workers decide where a pool is generated, never which worlds it holds."""
    import threading

    def worlds_seen(prefetch: bool, thread: bool, workers: int | None = None) -> list[torch.Tensor]:
        env = make_env(
            compose_cfg(
                "map.pool_size=4",
                "map.height=12",
                "map.width=12",
                f"map.prefetch={prefetch}",
                f"map.prefetch_thread={thread}",
                f"map.workers={'null' if workers is None else workers}",
            ),  # fmt: skip
            num_envs=2,
        )
        seen = []
        td = env.reset()
        for _ in range(40):
            td["action"] = torch.full((2,), UP)
            _, td = env.step_and_maybe_reset(td)
            seen.append(env.worlds.blocked[env.world_id].clone())
        generations = env.pool.generation
        env.close()
        env.close()  # idempotent
        return seen, generations

    def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
        return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))

    (a, ga), (b, gb) = worlds_seen(True, True), worlds_seen(True, True)
    assert ga >= 2 and ga == gb and same(a, b)
    assert not [t for t in threading.enumerate() if t.name.startswith("hybridnav-worlds")]
    for workers in (None, 1, 3):  # generated when needed: the same stream
        c, gc = worlds_seen(True, False, workers)
        assert gc == ga and same(a, c), workers
    assert same(a, worlds_seen(True, True, 2)[0])
    # without prefetching a pool's seed is drawn when it is needed: another stream, on any thread count
    d, e = worlds_seen(False, False, 1)[0], worlds_seen(False, False, 2)[0]
    assert same(d, e) and not same(a, d)


def test_a_given_pool_is_fixed_and_restarts_in_order():
    from hybridnav.env import WorldPool
    from hybridnav.worlds import Worlds

    blocked, marks = parse_ascii_map("S.....")
    pool = Worlds.cat(make_world(blocked, marks["S"], (0, 3)), make_world(blocked, marks["S"], (0, 5)))
    env = make_env(settings("env=static"), num_envs=1, worlds=pool)
    assert isinstance(env.pool, WorldPool) and env.pool.fixed and env.pool.size == 2
    ids, moved = env.pool.draw(5, env.world_id)
    assert ids.tolist() == [0, 1, 0, 1, 0] and moved is None  # cycles, never replaced
    env.set_seed(3)
    assert env.pool.draw(1, env.world_id)[0].tolist() == [0] and env.pool.generation == 0
    assert env.worlds is env.pool.worlds


def test_a_failed_construction_closes_cleanly():
    with pytest.raises(ValueError, match="free cells"):
        GridNavEnv(settings("map.height=4", "map.width=4", "env.dynamic_density=0.5"), num_envs=1)
