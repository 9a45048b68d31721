"""The batched experts: the window search against brute force, each rule's choice on hand-made views,
and their safety on generated worlds (they never collide with an obstacle they can see)."""

from __future__ import annotations

import collections

import pytest
import torch
from tensordict import TensorDict

from hybridnav.config import FovSettings
from hybridnav.env import make_env
from hybridnav.env.grid_env import DOWN, IDLE, RIGHT, UP
from hybridnav.evaluation import (
    FieldReplanPolicy,
    FovReplanPolicy,
    GoalReplanPolicy,
    ReactivePolicy,
    run_episodes,
)
from hybridnav.experts import (
    UNREACHABLE,
    fov_replan_actions,
    goal_replan_actions,
    progress_field,
    reactive_actions,
)

from conftest import compose_cfg

S, H = 15, 7  # window size and centre


def brute_progress(passable: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """max_t value(t) - dist(c, t) by one BFS per cell."""
    out = torch.full((S, S), -UNREACHABLE, dtype=torch.int64)
    for r in range(S):
        for c in range(S):
            if not passable[r, c]:
                continue
            dist = {(r, c): 0}
            queue = collections.deque([(r, c)])
            best = -UNREACHABLE
            while queue:
                x = queue.popleft()
                if value[x] >= 0:
                    best = max(best, int(value[x]) - dist[x])
                for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    y = (x[0] + dr, x[1] + dc)
                    if 0 <= y[0] < S and 0 <= y[1] < S and passable[y] and y not in dist:
                        dist[y] = dist[x] + 1
                        queue.append(y)
            out[r, c] = best
    return out


def test_progress_field_matches_brute_force_search():
    g = torch.Generator().manual_seed(3)
    passable = torch.rand(6, S, S, generator=g) > 0.3
    value = torch.where(
        torch.rand(6, S, S, generator=g) > 0.95, torch.randint(0, 40, (6, S, S), generator=g), -1
    )
    field = progress_field(passable, value)
    for i in range(6):
        assert torch.equal(field[i], brute_progress(passable[i], value[i])), i


def observation(static=(), moving=(), ahead=(), reached=(), goal=None) -> torch.Tensor:
    """One (1, 2, S, S) observation frame from window cells (row, col); moving obstacles carry the default
    ``fov.moving_value``."""
    obs = torch.zeros(1, 2, S, S)
    for rc in static:
        obs[0, 0][rc] = 1.0
    for rc in moving:
        obs[0, 0][rc] = FovSettings.moving_value
    for rc in ahead:
        obs[0, 1][rc] = 1.0
    for rc in reached:
        obs[0, 1][rc] = 0.5
    if goal is not None:
        obs[0, 1][goal] = 2.0
    return obs


PATH_RIGHT = [(H, H + k) for k in range(1, 8)]  # guidance ahead, straight to the right


def test_reactive_steps_ahead_when_clear():
    assert int(reactive_actions(observation(ahead=PATH_RIGHT, reached=[(H, H)]))) == RIGHT


@pytest.mark.parametrize("obstacle", [(H, H + 1), (H - 1, H + 1), (H + 1, H + 1), (H, H + 2)])
def test_reactive_idles_when_an_obstacle_is_on_or_next_to_the_cell_ahead(obstacle):
    obs = observation(ahead=PATH_RIGHT, reached=[(H, H)], moving=[obstacle])
    assert int(reactive_actions(obs)) == IDLE


def test_reactive_ignores_far_obstacles_and_prefers_the_goal():
    obs = observation(ahead=[(H - 1, H)], goal=(H, H + 1), moving=[(H + 4, H + 4)])
    assert int(reactive_actions(obs)) == RIGHT


def window_index(cells) -> torch.Tensor:
    gi = torch.full((1, S, S), -1, dtype=torch.int64)
    for k, rc in enumerate(cells):
        gi[0][rc] = k
    return gi


def test_fov_replan_follows_the_guidance_and_detours_round_a_blocking_obstacle():
    cells = [(H, H + k) for k in range(8)]  # indices 0 (the robot) .. 7
    gi, progress = window_index(cells), torch.tensor([0])
    free = torch.zeros(1, S, S, dtype=torch.bool)
    assert int(fov_replan_actions(free, free, gi, progress)) == RIGHT
    moving = free.clone()
    moving[0, H, H + 1] = True  # an obstacle on the next guidance cell: go round it, never into it
    assert int(fov_replan_actions(free, moving, gi, progress)) in (UP, DOWN)
    static = free.clone()
    static[0, H - 1, :] = static[0, H + 1, :] = True  # ... unless it is a corridor: then wait
    assert int(fov_replan_actions(static, moving, gi, progress)) == IDLE


def test_fov_replan_never_steps_next_to_a_visible_obstacle():
    cells = [(H, H + k) for k in range(8)]
    free = torch.zeros(1, S, S, dtype=torch.bool)
    moving = free.clone()
    moving[0, H - 1, H + 1] = True  # next to the cell ahead: it could step into it
    assert int(fov_replan_actions(free, moving, window_index(cells), torch.tensor([0]))) in (DOWN, IDLE)


def _corridor_goal_dist(rows: range) -> torch.Tensor:
    """A horizontal corridor over window ``rows``, the goal far to the right: goal distances fall by one
    per column to the right (-1 on the walls)."""
    gd = torch.full((1, S, S), -1, dtype=torch.int64)
    for r in rows:
        gd[0, r] = 100 - torch.arange(S) + (r - rows.start)
    return gd


def test_goal_replan_descends_the_static_goal_distance():
    gd = _corridor_goal_dist(range(H, H + 2))
    none = torch.zeros(1, S, S, dtype=torch.bool)
    assert int(goal_replan_actions(gd < 0, none, gd, none)) == RIGHT


def test_goal_replan_passes_obstacles_side_by_side_when_their_routes_allow_it():
    # a two-wide corridor, the robot in its lower lane; a train of obstacles in the upper lane, above
    # and ahead of it, whose routes stay in that lane
    gd = _corridor_goal_dist(range(H - 1, H + 1))
    static = gd < 0
    moving = torch.zeros(1, S, S, dtype=torch.bool)
    moving[0, H - 1, H : H + 3] = True
    reach = torch.zeros_like(moving)
    reach[0, H - 1, H - 1 : H + 4] = True
    # the rule that avoids every cell next to an obstacle waits; the route-aware one passes
    assert int(goal_replan_actions(static, moving, gd, None)) == IDLE
    assert int(goal_replan_actions(static, moving, gd, reach)) == RIGHT
    # it never steps onto a cell an obstacle may reach
    reach[0, H, H + 1] = True
    assert int(goal_replan_actions(static, moving, gd, reach)) == IDLE


def test_goal_replan_plans_round_an_obstacle_blocking_its_lane():
    gd = _corridor_goal_dist(range(H, H + 2))
    moving = torch.zeros(1, S, S, dtype=torch.bool)
    moving[0, H, H + 2 : H + 5] = True  # a train ahead in the robot's lane: change lanes now
    assert int(goal_replan_actions(gd < 0, moving, gd, moving.clone())) == DOWN


def test_the_window_goal_distance_and_obstacle_reach_match_the_world():
    env = make_env(compose_cfg("map=maze", "map.pool_size=8", "map.prefetch=false", "seed=2"), num_envs=4)
    td = env.reset()
    gd = env.window_goal_distance()
    w = env.pool.worlds
    for i in range(4):
        r, c = (int(x) for x in env.pos[i])
        world = w.goal_dist[int(env.world_id[i])]
        for dr in (-2, 0, 3):
            for dc in (-1, 0, 2):
                rr, cc = r + dr, c + dc
                inside = 0 <= rr < env.height and 0 <= cc < env.width
                assert int(gd[i, H + dr, H + dc]) == (int(world[rr, cc]) if inside else -1)
    reach = env.window_obstacle_reach()
    for _ in range(5):  # every obstacle ends the step on a cell the reach marked (when in view)
        before = reach
        td.set("action", torch.full((4,), IDLE))
        _, td = env.step_and_maybe_reset(td)
        cells = env.obstacles.cell
        for i in range(4):
            r, c = (int(x) for x in env.pos[i])
            for cell in cells[i].tolist():
                orow, ocol = cell // env.width - r + H, cell % env.width - c + H
                if 0 <= orow < S and 0 <= ocol < S and not bool(td["done"][i]):
                    assert bool(before[i, orow, ocol])
        reach = env.window_obstacle_reach()


@pytest.mark.parametrize("policy_cls", [ReactivePolicy, FovReplanPolicy, GoalReplanPolicy, FieldReplanPolicy])
def test_experts_never_collide_on_generated_worlds(policy_cls):
    cfg = compose_cfg("map.pool_size=48", "map.prefetch=false", "env.dynamic_density=0.03", "seed=5")
    env = make_env(cfg, num_envs=16)
    result = run_episodes(env, policy_cls(), 48, seed=5)
    assert len(result.records) == 48
    assert not any(r.collision for r in result.records)
    if policy_cls is not ReactivePolicy:  # the replanners also get through
        assert sum(r.success for r in result.records) >= 44


def test_fov_replan_reads_the_env_state_view_consistently_with_the_observation():
    """The window guidance index marks as ahead exactly the cells the observation shows as ahead."""
    env = make_env(compose_cfg("map.pool_size=16", "map.prefetch=false"), num_envs=8)
    td = env.reset()
    for _ in range(30):
        guide = td["observation"][:, -1]
        ahead = env.window_guidance_index() > env.progress.view(-1, 1, 1)
        assert torch.equal(ahead, (guide == 1.0) | (guide == 2.0))
        td.set("action", FovReplanPolicy().act(env, td, torch.ones(8, dtype=torch.bool)))
        out, td = env.step_and_maybe_reset(td)
        assert isinstance(td, TensorDict)
