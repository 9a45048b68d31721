"""Re-anchored guidance (``guidance.replan``): the path shown starts at the robot, the reward pays new
minimum distances to the goal, the goal's distance field comes with every world."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
import torch
from hydra.errors import ConfigCompositionException
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from hybridnav.env import make_env
from hybridnav.env.grid_env import DOWN, GOAL, IDLE, LEFT, PATH_AHEAD, PATH_DONE, RIGHT, UP
from hybridnav.maps import parse_ascii_map
from hybridnav.worlds import dist_dtype, generate_worlds, make_world

from conftest import WALLED, compose_cfg, settings

R1, R2, RT, RC = -1.0, 10.0, 100.0, -100.0
REPLAN = ["env=static", "guidance.replan=true"]
MOVES = {(-1, 0): UP, (1, 0): DOWN, (0, -1): LEFT, (0, 1): RIGHT}


def bfs_distances(blocked: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Brute-force 4-connected distances to ``goal`` (H, W), -1 where unreachable."""
    h, w = blocked.shape
    dist = np.full((h, w), -1)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        r, c = queue.popleft()
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and not blocked[nr, nc] and dist[nr, nc] < 0:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


def scenario(text: str, overrides=REPLAN, path=None):
    blocked, marks = parse_ascii_map(text)
    world = make_world(blocked, marks["S"], marks["G"], path=path)
    env = make_env(settings(*overrides), num_envs=1, worlds=world)
    env.reset()
    return env, blocked, marks


def act(env, a: int) -> tuple[float, bool, torch.Tensor]:
    out = env.step(TensorDict({"action": torch.tensor([a])}, batch_size=[1]))["next"]
    return out["reward"].item(), out["terminated"].item(), out["observation"][0]


def shown_cells(obs: torch.Tensor, pos: tuple[int, int], half: int, value: float) -> set[tuple[int, int]]:
    """Map cells whose newest guidance channel holds ``value``."""
    rows, cols = (obs[-1] == value).nonzero(as_tuple=True)
    return {(int(r) - half + pos[0], int(c) - half + pos[1]) for r, c in zip(rows, cols, strict=True)}


def assert_shortest_path_from(cells: set, goal_shown: set, start, goal, dist: np.ndarray) -> None:
    """``cells`` (ahead) plus the goal are exactly one shortest path from ``start`` to ``goal``."""
    assert goal_shown == {goal}
    path = cells | {goal}
    assert start in cells
    assert len(path) == dist[start] + 1  # as many cells as a shortest path has
    assert sorted(int(dist[c]) for c in path) == list(range(dist[start] + 1))  # one per distance
    for c in path - {goal}:  # each cell is followed by a neighbour one move closer, on the path
        nxt = [(c[0] + dr, c[1] + dc) for dr, dc in MOVES if (c[0] + dr, c[1] + dc) in path]
        assert any(dist[n] == dist[c] - 1 for n in nxt), c


@pytest.mark.parametrize("height, width", [(12, 17), (5, 130)])  # one and three packed words per row
def test_goal_distance_field_of_generated_worlds_is_the_bfs_distance(height, width):
    gen = torch.Generator().manual_seed(0)
    worlds = generate_worlds(8, 2, gen, height=height, width=width, density=0.3)
    assert worlds.goal_dist.shape == (8, height, width) and worlds.goal_dist.dtype == torch.int16
    for i in range(8):
        goal = divmod(int(worlds.goal[i]), width)
        assert np.array_equal(worlds.goal_dist[i].numpy(), bfs_distances(worlds.blocked[i].numpy(), goal))
    start_dist = worlds.goal_dist.view(8, -1).gather(1, worlds.start.unsqueeze(1)).squeeze(1)
    assert torch.equal(start_dist.long(), worlds.path_len)  # the guidance is a shortest path
    assert dist_dtype(200, 200) == torch.int32  # distances up to H * W - 1 must fit


def test_guidance_is_reanchored_at_the_robot_after_it_leaves_the_path():
    env, blocked, marks = scenario(WALLED)
    dist = bfs_distances(blocked, marks["G"])
    h = env.half
    walk = (DOWN, DOWN, DOWN, DOWN, DOWN, RIGHT)  # off the stored guidance (through the upper gap)
    for action in walk:
        reward, term, obs = act(env, action)
        assert not term
    pos = tuple(env.pos[0].tolist())
    assert pos == (5, 1) and dist[pos] == 10
    ahead = shown_cells(obs, pos, h, PATH_AHEAD)
    assert_shortest_path_from(ahead, shown_cells(obs, pos, h, GOAL), pos, marks["G"], dist)
    assert (6, 4) in ahead and (0, 4) not in ahead  # now through the lower gap
    assert not (obs[-1] == PATH_DONE).any()  # 0.5 has no meaning with replan
    # without replan the same walk leaves the robot off its (stored) guidance
    plain, *_ = scenario(WALLED, overrides=["env=static"])
    for action in walk:
        *_, plain_obs = act(plain, action)
    assert plain_obs[-1, h, h] == 0.0 and obs[-1, h, h] == PATH_AHEAD


def test_at_the_start_the_reanchored_path_is_the_stored_guidance():
    cfg = compose_cfg("map.height=20", "map.width=20", "map.pool_size=32", "guidance.replan=true")
    env = make_env(cfg, num_envs=32)
    obs = env.reset()["observation"][:, -1]  # (N, S, S)
    s, h, w = env.fov, env.half, env.width
    for i in range(32):
        wid = int(env.world_id[i])
        path = env.worlds.path[wid, : min(int(env.worlds.path_len[wid]), 2 * (s - 1)) + 1]
        r0, c0 = env.pos[i].tolist()
        expected = torch.zeros(s, s)
        for cell in path.tolist():
            r, c = cell // w - r0 + h, cell % w - c0 + h
            if 0 <= r < s and 0 <= c < s:
                expected[r, c] = PATH_AHEAD
        goal = int(env.worlds.goal[wid])
        gr, gc = goal // w - r0 + h, goal % w - c0 + h
        if 0 <= gr < s and 0 <= gc < s:
            expected[gr, gc] = GOAL
        assert torch.equal(obs[i], expected), i


def test_reward_pays_new_minimum_distances_and_cannot_be_farmed():
    env, *_ = scenario(WALLED)
    assert act(env, RIGHT)[0] == R2  # distance 12 -> 11
    assert act(env, LEFT)[0] == R1  # back
    assert act(env, RIGHT)[0] == R1  # distance 11 again: already paid
    # circling over (0, 0), (1, 0) and (0, 1) (distances 12, 11, 11) and idling only ever pays r1
    total = sum(act(env, a)[0] for _ in range(10) for a in (LEFT, DOWN, UP, RIGHT, IDLE))
    assert total == 50 * R1
    assert act(env, RIGHT)[0] == R2  # a new minimum pays again
    assert env.best_dist.item() == 10


@pytest.mark.parametrize("route", ["stored", "staircase"])
def test_any_shortest_walk_earns_r2_per_move_and_the_terminal_reward(route):
    blocked, marks = parse_ascii_map(WALLED)
    # another shortest path than the stored guidance: it leaves P_g and pays no rejoin bonus with replan
    stairs = [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (2, 3), (2, 4), (2, 5), (3, 5), (3, 6), (4, 6), (4, 7)]
    stairs.append((4, 8))
    results = {}
    for overrides in (REPLAN, ["env=static"]):
        env, *_ = scenario(WALLED, overrides=overrides)
        stored = [tuple(c) for c in env.guidance_path(0).tolist()]
        assert stairs != stored
        cells = stored if route == "stored" else stairs
        total = 0.0
        for a, b in zip(cells[:-1], cells[1:], strict=True):
            reward, term, _ = act(env, MOVES[(b[0] - a[0], b[1] - a[1])])
            total += reward
        assert term and env.pos[0].tolist() == list(marks["G"])
        results[overrides[-1]] = total
    length = int(bfs_distances(blocked, marks["G"])[marks["S"]])
    assert results["guidance.replan=true"] == R2 * (length - 1) + RT
    if route == "stored":  # the same as the paper's reading pays the A* follower
        assert results["env=static"] == results["guidance.replan=true"]


def test_reward_only_replan_shows_just_the_goal_and_a_collision_pays_as_before():
    env, *_ = scenario(WALLED, overrides=[*REPLAN, "guidance.observe=false"])
    reward, term, obs = act(env, RIGHT)
    assert reward == R2 and set(obs[-1].unique().tolist()) <= {0.0, GOAL}
    reward, term, _ = act(env, UP)  # off the map
    assert (reward, term) == (RC, True)


def test_observe_only_replan_pays_r1_for_every_step():
    env, *_ = scenario(WALLED, overrides=[*REPLAN, "guidance.reward=false"])
    assert [act(env, RIGHT)[0] for _ in range(3)] == [R1, R1, R1]


def test_robot_always_sees_its_path_in_dynamic_rollouts():
    cfg = compose_cfg("map.height=20", "map.width=20", "map.pool_size=16", "guidance.replan=true")
    env = make_env(cfg, num_envs=16)
    env.set_seed(0)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    h = env.half
    for _ in range(60):
        td["action"] = torch.randint(0, 5, (16,), generator=gen)
        out, td = env.step_and_maybe_reset(td)
        centre = out["next", "observation"][:, -1, h, h]
        success = out["next", "success"].squeeze(1)
        # on its own path, or on the goal it just reached
        assert torch.equal(centre, torch.where(success, GOAL, PATH_AHEAD))
        assert torch.equal(td["observation"][:, -1, h, h], torch.full((16,), PATH_AHEAD))  # after resets


@pytest.mark.parametrize(
    "extra", [[], ["guidance.observe=false"], ["guidance.reward=false"], ["fov.size=7", "env.max_steps=30"]]
)
@pytest.mark.parametrize("num_envs", [1, 32])
def test_check_env_specs_with_replan(extra, num_envs):
    cfg = compose_cfg("map.height=16", "map.width=16", "map.pool_size=16", "guidance.replan=true", *extra)
    env = make_env(cfg, num_envs=num_envs)
    check_env_specs(env, seed=0)
    env.rollout(40, break_when_any_done=False)


def test_replan_with_the_guidance_off_is_an_error_naming_the_key():
    with pytest.raises(ValueError, match=r"guidance\.replan"):
        settings("guidance=off", "guidance.replan=true")
    # a typed boolean takes true/false, yes/no, on/off, 1/0; anything else is rejected while composing
    with pytest.raises(ConfigCompositionException, match=r"guidance\.replan=maybe"):
        settings("guidance.replan=maybe")
