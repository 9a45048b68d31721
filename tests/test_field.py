"""The goal's distance field as guidance (``guidance.field``): what the channel shows, what it needs, and
the ``field_replan`` expert, which decides on nothing the observation does not show."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from hybridnav.checkpoint import INPUT_KEYS, config_differences
from hybridnav.env import GridNavEnv, make_env
from hybridnav.env.grid_env import IDLE, RIGHT, UP
from hybridnav.env.single import SingleWorld
from hybridnav.experts import best_set, expert_actions, first_best, goal_replan_actions, goal_replan_scores
from hybridnav.maps import parse_ascii_map
from hybridnav.training import imitation
from hybridnav.training.config import run_settings
from hybridnav.worlds import make_world

from conftest import WALLED, compose_cfg, settings

FIELD = ["guidance.replan=true", "guidance.field=true"]
S, H = 15, 7
SCALE = 2 * (S - 1)  # moves of the field's unit


def expected_channel(env, goal_mark: bool = False) -> torch.Tensor:
    """The field channel from the world's goal distances, (N, S, S); with ``goal_mark`` 2 on the goal."""
    d = env.window_goal_distance().to(torch.float32)
    gain = ((d[:, H : H + 1, H : H + 1] - d) / SCALE).clamp(-1.0, 1.0)
    if goal_mark:
        gain = torch.where(d == 0, torch.full_like(gain, 2.0), gain)
    return torch.where(d < 0, torch.full_like(gain, -1.0), gain)


def test_the_channel_shows_how_much_closer_to_the_goal_each_cell_is():
    blocked, marks = parse_ascii_map(WALLED)
    env = make_env(
        settings("env=static", *FIELD), num_envs=1, worlds=make_world(blocked, marks["S"], marks["G"])
    )
    obs = env.reset()["observation"]
    field = obs[0, -1]
    assert float(field[H, H]) == 0.0  # the robot's own cell
    assert float(field[H, H + 1]) == pytest.approx(1 / SCALE)  # one move closer (right)
    assert float(field[H - 1, H]) == -1.0  # above the map
    assert float(field[H, H + 4]) == -1.0  # the wall
    # the view channel is the paper's: 1 on the wall, 0 on free cells
    assert float(obs[0, -2, H, H + 4]) == 1.0 and float(obs[0, -2, H, H + 1]) == 0.0
    td = env.step(env.reset().set("action", torch.tensor([RIGHT])))["next"]
    assert float(td["observation"][0, -1, H, H - 1]) == pytest.approx(-1 / SCALE)  # where it came from


@pytest.mark.parametrize(("family", "goal_mark"), [("maze", False), ("warehouse", False), ("rooms", True)])
def test_the_channel_matches_the_goal_distances_in_dynamic_rollouts(family, goal_mark):
    extra = ["guidance.field_goal=true"] if goal_mark else []
    cfg = compose_cfg(f"map={family}", "map.pool_size=16", "map.prefetch=false", "seed=3", *FIELD, *extra)
    env = make_env(cfg, num_envs=8)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    obstacles_seen = goal_seen = False
    for _ in range(40):
        assert torch.equal(td["observation"][:, -1], expected_channel(env, goal_mark))
        obstacles_seen |= bool((td["observation"][:, -2] == env.moving_value).any())
        goal_seen |= bool((td["observation"][:, -1] == 2.0).any())
        td.set("action", torch.randint(0, 5, (8,), generator=gen))
        _, td = env.step_and_maybe_reset(td)
    assert obstacles_seen  # the view channel still shows the moving obstacles beside the field
    assert goal_seen == goal_mark  # only the marked field shows a 2, and the rollouts see a goal


def test_the_goal_mark_needs_the_field_and_names_the_key():
    with pytest.raises(ValueError, match=r"guidance\.field_goal"):
        settings("guidance.replan=true", "guidance.field_goal=true")


def test_the_field_needs_the_re_anchored_guidance_and_names_the_key():
    with pytest.raises(ValueError, match=r"guidance\.field.*guidance\.replan=False"):
        settings("guidance.field=true")
    with pytest.raises(ValueError, match=r"guidance\.field"):
        settings(*FIELD, "guidance.observe=false")


def test_the_single_world_env_refuses_the_field_naming_the_key():
    env = make_env(settings(*FIELD, "map.height=16", "map.width=16", "map.pool_size=4"), num_envs=1)
    with pytest.raises(ValueError, match=r"guidance\.field"):
        SingleWorld(env)


def test_a_model_trained_on_the_field_is_refused_without_it():
    stored = {"guidance": {"replan": True, "field": True}}
    assert config_differences(stored, {"guidance": {"replan": True}}, keys=INPUT_KEYS) == [
        ("guidance.field", True, False)
    ]
    assert (
        config_differences({"guidance": {"replan": True}}, {"guidance": {"replan": True}}, keys=INPUT_KEYS)
        == []
    )
    marked = {"guidance": {"replan": True, "field": True, "field_goal": True}}
    assert config_differences(marked, stored, keys=INPUT_KEYS) == [("guidance.field_goal", True, False)]


def decoded_goal_distance(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The window's goal distances read back from the last frame alone (exact up to a constant, and
    exact where the goal is in view: the one inner cell with no neighbour closer to it), and which windows
    show no clipped free cell (where the read-back is exact)."""
    field, view = obs[:, -1], obs[:, -2]
    free = view != 1.0
    dist = torch.where(field > -1.0, torch.round(-field * SCALE).to(torch.int64) + 4 * SCALE, -1)
    exact = ~((field.abs() == 1.0) & free).flatten(1).any(1)
    inner = dist[:, 1:-1, 1:-1]
    higher = torch.stack([dist[:, :-2, 1:-1], dist[:, 2:, 1:-1], dist[:, 1:-1, :-2], dist[:, 1:-1, 2:]])
    is_goal = (inner >= 0) & ((higher < 0) | (higher > inner)).all(0)
    goal = torch.where(is_goal, inner, 0).flatten(1).max(1).values.view(-1, 1, 1)
    return torch.where(dist >= 0, dist - goal, -1), exact


def test_field_replan_decides_on_what_the_observation_shows():
    cfg = compose_cfg(
        "map=mix", "map.pool_size=32", "map.prefetch=false", "seed=4", "env.dynamic_density=0.02", *FIELD
    )
    env = make_env(cfg, num_envs=16)
    td = env.reset()
    checked = 0
    for _ in range(30):
        obs = td["observation"]
        view = obs[:, -2]
        dist, exact = decoded_goal_distance(obs)
        from_obs = goal_replan_actions(view == 1.0, view == env.moving_value, dist, None)
        label = expert_actions("field_replan", env, td)
        assert torch.equal(from_obs[exact], label[exact])
        checked += int(exact.sum())
        td.set("action", label)
        _, td = env.step_and_maybe_reset(td)
    assert checked >= 16 * 30 // 2  # most windows show no clipped cell


def test_field_replan_avoids_the_cells_next_to_an_obstacle_where_goal_replan_passes():
    gd = torch.full((1, S, S), -1, dtype=torch.int64)
    gd[0, H] = torch.arange(S - 1, -1, -1)  # a lane to the goal on the right
    gd[0, H + 1] = gd[0, H] + 1
    moving = torch.zeros(1, S, S, dtype=torch.bool)
    moving[0, H + 1, H + 1] = True  # an obstacle beside the next lane cell, parked on its own route
    reach = moving.clone()
    static = gd < 0
    assert int(goal_replan_actions(static, moving, gd, reach)) == RIGHT  # routes known: pass side by side
    assert int(goal_replan_actions(static, moving, gd, None)) in (IDLE, UP)  # field_replan's rule: wait


def test_imitation_stores_the_field_exactly():
    world = settings("map.height=20", "map.width=20", "map.pool_size=8", "map.prefetch=false", *FIELD)
    steps = imitation.storage_steps(world)
    assert steps == SCALE
    env = GridNavEnv(world, num_envs=8)
    first = GridNavEnv(world, num_envs=8).reset()
    obs, labels, _, _ = imitation._collect(
        env, "field_replan", None, 64, torch.Generator().manual_seed(0), steps
    )
    assert obs.dtype == torch.int8 and labels.shape == (64,)
    assert torch.equal(obs[:8].float().div_(steps), first.get("observation"))
    assert obs.float().div_(steps).unique().numel() > 10  # the field's levels survive storage


def test_a_moving_value_the_field_storage_cannot_hold_is_refused_naming_the_key():
    imitation.check_storable(settings(*FIELD))  # 2.0 = 56 / 28
    with pytest.raises(ValueError, match=r"'fov\.moving_value' must be a multiple of 1/28 .*5\.0"):
        imitation.check_storable(settings(*FIELD, "fov.moving_value=5.0"))


def test_the_best_set_holds_every_equally_good_move_and_the_action_is_its_first():
    gd = torch.full((1, S, S), -1, dtype=torch.int64)
    rows, cols = torch.meshgrid(torch.arange(S), torch.arange(S), indexing="ij")
    gd[0] = (rows - 0).abs() + (cols - (S - 1)).abs()  # an open window, the goal up and to the right
    none = torch.zeros(1, S, S, dtype=torch.bool)
    scores = goal_replan_scores(none, none, gd, None)
    assert best_set(scores).tolist() == [[True, False, False, True, False]]  # up and right, not idle
    assert int(first_best(scores)) == UP
    moving = none.clone()
    moving[0, H - 2, H] = True  # an obstacle two cells up: the cell above is next to it
    scores = goal_replan_scores(none, moving, gd, None)
    assert (
        best_set(scores).tolist() == [[False, False, False, True, False]] and int(first_best(scores)) == RIGHT
    )


def test_collected_best_sets_hold_the_experts_action():
    world = settings("map=mix", "map.pool_size=8", "map.prefetch=false", "env.dynamic_density=0.02", *FIELD)
    steps = imitation.storage_steps(world)
    runs = [
        imitation._collect(
            GridNavEnv(world, num_envs=8), "field_replan", None, 400, torch.Generator(), steps, c
        )
        for c in (False, True)
    ]
    (obs, labels, _, _), (obs2, sets, _, _) = runs
    assert torch.equal(obs, obs2) and sets.shape == (400, 5) and sets.dtype == torch.bool
    assert sets.gather(1, labels.unsqueeze(1)).all()  # the action is always in its set
    assert (sets.sum(1) > 1).any()  # and some states have more than one best action


def test_a_set_label_pays_for_the_probability_of_the_whole_set():
    net = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(6 * S * S, 5))
    torch.nn.init.zeros_(net[1].weight)
    torch.nn.init.zeros_(net[1].bias)  # uniform policy: loss log(5 / 2) for a set of two
    obs = torch.zeros(8, 6, S, S, dtype=torch.int8)
    sets = torch.zeros(8, 5, dtype=torch.bool)
    sets[:, UP] = sets[:, RIGHT] = True
    opt = torch.optim.SGD(net.parameters(), lr=0.0)
    fit = imitation._fit(net, opt, obs, sets, None, 1, 8, torch.Generator().manual_seed(0))
    assert fit["loss"] == pytest.approx(math.log(5 / 2), rel=1e-6)
    opt = torch.optim.Adam(net.parameters(), lr=0.1)
    fit = imitation._fit(net, opt, obs, sets, None, 30, 8, torch.Generator().manual_seed(0))
    assert fit["accuracy"] == 1.0 and fit["loss"] < 0.05  # either one of the two is right


def test_an_unknown_ties_rule_is_refused_naming_the_key():
    with pytest.raises(ValueError, match=r"imitation\.ties.*'some'"):
        run_settings(compose_cfg("train.imitation=field_replan", "imitation.ties=some", *FIELD))


@pytest.mark.parametrize("num_envs", [1, 16])
def test_check_env_specs_with_the_field(num_envs):
    env = make_env(
        settings("map=warehouse", "map.pool_size=16", "map.prefetch=false", *FIELD), num_envs=num_envs
    )
    check_env_specs(env, seed=0)
    env.rollout(40, break_when_any_done=False)
