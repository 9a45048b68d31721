"""Outcome classes of evaluated episodes: the pure rules, hand-built worlds for every class, the
records and files of eval.py, and greedy vs sampled actions of a learned policy."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from PIL import Image, ImageColor

from hybridnav.checkpoint import save_checkpoint
from hybridnav.config import world_settings
from hybridnav.env.grid_env import DOWN, IDLE, LEFT, RIGHT, UP, GridNavEnv
from hybridnav.evaluation import AStarFollower, Policy, evaluate, load_learned_policy, run_episodes
from hybridnav.evaluation.report import OUTCOME_COLOURS, bar_chart, write_report
from hybridnav.maps import parse_ascii_map
from hybridnav.models import build_network
from hybridnav.planning import astar
from hybridnav.rollout.metrics import EpisodeRecord, read_episodes_csv, summarize, wilson_interval
from hybridnav.rollout.outcomes import (
    ENTERED,
    LOST,
    NO_COLLISION,
    OUTCOMES,
    STATIC,
    STAYED,
    STUCK,
    STUCK_MAX_CELLS,
    STUCK_WINDOW,
    SUCCESS,
    SWAP,
    WANDER,
    collision_kind,
    distinct_recent_cells,
    episode_outcome,
    guidance_in_view,
)
from hybridnav.worlds import Worlds, make_world

from conftest import CONF, compose_eval


def t(*rows) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.int64)


# ---------------------------------------------------------------- the pure rules
def test_collision_kind_names_each_kind_with_its_precedence():
    # 3 x 4 map, one static cell at (1, 2); width 4, so flat = row * 4 + col.
    blocked = torch.zeros(1, 3, 4, dtype=torch.bool)
    blocked[0, 1, 2] = True
    blocked = blocked.expand(7, 3, 4)
    pos = t([1, 1], [0, 0], [1, 1], [1, 1], [1, 1], [1, 1], [1, 1])
    target = t([1, 2], [-1, 0], [0, 1], [2, 1], [1, 0], [1, 1], [0, 1])
    before = t([11, 3], [11, 3], [2, 11], [9, 11], [4, 11], [0, 11], [11, 1])  # (N, K=2) flat cells
    after = t([11, 3], [11, 3], [1, 11], [9, 11], [5, 11], [0, 11], [11, 0])
    kind = collision_kind(pos, target, before, after, blocked)
    # static cell, off the map, an obstacle entering (0, 1), one that stayed on (2, 1), a swap
    # (1, 0) <-> (1, 1), an idle robot (safe: no obstacle enters its cell), a safe move.
    assert kind.tolist() == [STATIC, STATIC, ENTERED, STAYED, SWAP, NO_COLLISION, NO_COLLISION]
    # A static cell wins over an obstacle's cell (it cannot hold one anyway); no obstacles: no kind.
    assert collision_kind(t([1, 1]), t([1, 2]), t([6]), t([6]), blocked[:1]).tolist() == [STATIC]
    empty = torch.zeros(1, 0, dtype=torch.int64)
    assert collision_kind(t([1, 1]), t([0, 1]), empty, empty, blocked[:1]).tolist() == [NO_COLLISION]


def test_guidance_in_view_counts_only_unreached_cells_and_the_goal():
    width = 10
    path = t(0, 1, 2, 3, 4, 4)  # row 0, cols 0..4 (goal 4, index 4), padded with the goal
    pos = t([1, 1])  # view (half 1): rows 0..2, cols 0..2
    args = dict(path_len=t(4), goal=t(4), half=1, width=width)
    assert guidance_in_view(pos, path.unsqueeze(0), progress=t(1), **args).tolist() == [True]  # (0, 2)
    assert guidance_in_view(pos, path.unsqueeze(0), progress=t(2), **args).tolist() == [False]  # all paid
    far = t([1, 3])  # sees cols 2..4: the goal
    assert guidance_in_view(far, path.unsqueeze(0), progress=t(3), **args).tolist() == [True]
    # The goal counts even when the guidance given does not reach it.
    short = t(0, 1, 1, 1, 1, 1)
    goal_only = guidance_in_view(t([2, 9]), short.unsqueeze(0), t(1), t(1), t(29), 1, width)
    assert goal_only.tolist() == [True]


def test_distinct_recent_cells_reads_the_ring_buffer_window_only():
    w = STUCK_WINDOW
    # Env 0: walked 1..w+3 (the ring has wrapped: it holds steps 4..w+3), w distinct cells.
    walk = torch.arange(1, w + 4)
    ring0 = torch.zeros(w, dtype=torch.int64)
    ring0[(walk - 1) % w] = walk
    # Env 1: 3 steps over cells 7, 8, 7; the other slots hold stale cells of an earlier episode.
    ring1 = torch.full((w,), 99, dtype=torch.int64)
    ring1[:3] = t(7, 8, 7)
    got = distinct_recent_cells(torch.stack([ring0, ring1]), t(w + 3, 3), t(w + 3, 7))
    assert got.tolist() == [w, 2]


def test_episode_outcome_precedence_and_unended_episodes():
    got = episode_outcome(
        success=torch.tensor([True, True, False, False, False, False, False]),
        first_collision=t(STATIC, NO_COLLISION, ENTERED, NO_COLLISION, NO_COLLISION, NO_COLLISION, SWAP),
        truncated=torch.tensor([False, False, True, True, True, True, False]),
        lost=torch.tensor([False, False, True, True, False, False, False]),
        distinct_cells=t(1, 1, 1, 1, STUCK_MAX_CELLS, STUCK_MAX_CELLS + 1, 1),
    )
    # success wins over a collision (collisions that do not end episodes); a collision over a
    # timeout; lost over stuck.
    assert got.tolist() == [SUCCESS, SUCCESS, ENTERED, LOST, STUCK, WANDER, SWAP]
    with pytest.raises(ValueError, match="neither succeeded"):
        episode_outcome(
            torch.tensor([False]), t(NO_COLLISION), torch.tensor([False]), torch.tensor([True]), t(1)
        )


# ---------------------------------------------------------------- hand-built worlds
class Scripted(Policy):
    """Action ``plan(t)`` at step ``t`` of the episode, the same for every env."""

    name = "scripted"

    def __init__(self, plan: Callable[[int], int]) -> None:
        self.plan = plan
        self.t = 0

    def reset(self, env: GridNavEnv, env_ids: torch.Tensor) -> None:
        self.t = 0

    def act(self, env, td, active):
        action = torch.full((env.num_envs,), self.plan(self.t), dtype=torch.int64)
        self.t += 1
        return action


def world(text: str, obstacles: tuple[tuple[str, str], ...] = ()) -> Worlds:
    """Robot S -> G on the A* guidance; obstacle k walks the A* route a_k -> b_k and back."""
    blocked, marks = parse_ascii_map(text)
    routes = [astar(blocked, marks[a], marks[b]) for a, b in obstacles]
    return make_world(blocked, marks["S"], marks["G"], routes=routes)


def run(worlds: Worlds, policy: Policy, *overrides: str, num_envs: int = 1):
    settings = world_settings(compose_eval("fov.stack=1", *overrides))
    env = GridNavEnv(settings, num_envs=num_envs, worlds=worlds)
    return run_episodes(env, policy, len(worlds)).records


OPEN = """
    S.........G
    ...........
    ...........
    ...........
    ...........
"""  # the guidance runs along row 0 (the only shortest path)

ENTER = """
    #######
    SB..AG.
    #######
"""  # robot and obstacle meet head on; both step onto the same cell in step 2

STAY = """
    #######
    SB...AG
    #######
"""  # one cell more: in step 3 the obstacle may not step onto the robot's cell and stays; the robot
# walks onto it


def test_static_collision_off_the_map_and_into_a_static_cell():
    (rec,) = run(world(OPEN), Scripted(lambda _: UP))
    assert (rec.outcome, rec.collision, rec.steps) == ("collision_static", True, 1)
    (rec,) = run(world("S#..\n...G"), Scripted(lambda _: RIGHT))
    assert (rec.outcome, rec.steps) == ("collision_static", 1)


def test_collision_with_an_obstacle_entering_the_same_cell():
    (rec,) = run(world(ENTER, (("A", "B"),)), AStarFollower())
    assert (rec.outcome, rec.collision, rec.steps) == ("collision_moving_entered", True, 2)


def test_collision_with_an_obstacle_that_stayed():
    (rec,) = run(world(STAY, (("A", "B"),)), AStarFollower())
    assert (rec.outcome, rec.steps) == ("collision_moving_stayed", 3)


@pytest.mark.parametrize("num_envs", [1, 2])
def test_each_episode_keeps_its_own_first_collision(num_envs):
    # Two worlds played in order, one env after the other or side by side.
    both = Worlds.cat(world(STAY, (("A", "B"),)), world(ENTER.replace("AG.", "AG#"), (("A", "B"),)))
    records = run(both, AStarFollower(), num_envs=num_envs)
    assert [r.outcome for r in records] == ["collision_moving_stayed", "collision_moving_entered"]


def test_collisions_that_do_not_end_the_episode_keep_the_first_kind():
    # The robot keeps bumping the map edge, then walks the guidance to the goal: a success. Always
    # bumping: a timeout whose outcome is the first collision's kind.
    plan = lambda i: UP if i < 3 else RIGHT  # noqa: E731
    (rec,) = run(world(OPEN), Scripted(plan), "env.collision_ends_episode=false")
    assert (rec.outcome, rec.success, rec.collision) == ("success", True, True)
    (rec,) = run(world(OPEN), Scripted(lambda _: UP), "env.collision_ends_episode=false", "env.max_steps=5")
    assert (rec.outcome, rec.timeout, rec.collision) == ("collision_static", True, True)


@pytest.mark.parametrize("guidance", ["on", "off"])
def test_timeout_lost_when_no_unreached_guidance_is_in_view(guidance):
    # Field of view 3 x 3: three steps down, row 0 (the guidance) is out of sight; one step down it
    # is not (cell (0, 1) is ahead). The classification reads the env's guidance state, so hiding the
    # path from the observation (guidance=off) changes nothing.
    common = ("fov.size=3", "env.max_steps=30", f"guidance={guidance}")
    (rec,) = run(world(OPEN), Scripted(lambda i: DOWN if i < 3 else IDLE), *common)
    assert (rec.outcome, rec.timeout, rec.steps) == ("timeout_lost", True, 30)
    (rec,) = run(world(OPEN), Scripted(lambda i: DOWN if i < 1 else IDLE), *common)
    assert rec.outcome == "timeout_stuck"
    if guidance == "on":  # re-anchored guidance starts at the robot: it sees a path to follow
        (rec,) = run(
            world(OPEN), Scripted(lambda i: DOWN if i < 3 else IDLE), *common, "guidance.replan=true"
        )
        assert rec.outcome == "timeout_stuck"


def test_timeout_stuck_when_idling_or_cycling_over_few_cells():
    (rec,) = run(world(OPEN), Scripted(lambda _: IDLE), "env.max_steps=60")
    assert (rec.outcome, rec.steps) == ("timeout_stuck", 60)
    (rec,) = run(world(OPEN), Scripted(lambda i: (RIGHT, LEFT)[i % 2]), "env.max_steps=60")
    assert rec.outcome == "timeout_stuck"
    # A loop over exactly STUCK_MAX_CELLS = 4 cells is still stuck.
    assert STUCK_MAX_CELLS == 4
    (rec,) = run(world(OPEN), Scripted(lambda i: (DOWN, RIGHT, UP, LEFT)[i % 4]), "env.max_steps=60")
    assert rec.outcome == "timeout_stuck"
    # Short episodes look back over their own steps only: idling 8 steps is stuck.
    (rec,) = run(world(OPEN), Scripted(lambda _: IDLE), "env.max_steps=8")
    assert (rec.outcome, rec.steps) == ("timeout_stuck", 8)


def test_timeout_wander_when_moving_over_more_cells_with_guidance_in_view():
    loop6 = (DOWN, RIGHT, RIGHT, UP, LEFT, LEFT)  # (0,0) (1,0) (1,1) (1,2) (0,2) (0,1) and back
    (rec,) = run(world(OPEN), Scripted(lambda i: loop6[i % 6]), "env.max_steps=60")
    assert (rec.outcome, rec.timeout) == ("timeout_wander", True)
    # Walking 8 cells down and right in an 8-step episode: 8 distinct cells, wander.
    (rec,) = run(world(OPEN), Scripted(lambda i: (DOWN, RIGHT)[i % 2]), "env.max_steps=8")
    assert rec.outcome == "timeout_wander"


def test_only_the_last_window_of_steps_decides_stuck_or_wander():
    loop6 = (DOWN, RIGHT, RIGHT, UP, LEFT, LEFT)
    steps = STUCK_WINDOW + 30
    moved_then_idled = Scripted(lambda i: loop6[i % 6] if i < 30 else IDLE)
    (rec,) = run(world(OPEN), moved_then_idled, f"env.max_steps={steps}")
    assert rec.outcome == "timeout_stuck"
    idled_then_moved = Scripted(lambda i: IDLE if i < 30 else loop6[i % 6])
    (rec,) = run(world(OPEN), idled_then_moved, f"env.max_steps={steps}")
    assert rec.outcome == "timeout_wander"


# ---------------------------------------------------------------- eval.py's files
def test_eval_files_carry_the_outcomes(tmp_path):
    cfg = compose_eval(
        "policy=random",
        "map.height=10",
        "map.width=10",
        "eval.episodes=24",
        "eval.num_envs=5",
        "env.max_steps=40",
    )
    out = evaluate(cfg, tmp_path, echo=False)
    rows = read_episodes_csv(tmp_path / "episodes.csv")
    assert "outcome" in (tmp_path / "episodes.csv").read_text().splitlines()[0].split(",")
    assert list(out["outcomes"]) == list(OUTCOMES)
    for name, o in out["outcomes"].items():
        assert o["count"] == sum(r.outcome == name for r in rows)
        assert o["rate"] == pytest.approx(o["count"] / 24)
        assert o["ci95"][0] <= o["rate"] <= o["ci95"][1]
    assert sum(o["count"] for o in out["outcomes"].values()) == 24
    collided = sum(o["count"] for k, o in out["outcomes"].items() if k.startswith("collision_"))
    assert collided == out["collisions"] > 0  # a random walk collides
    assert out["outcome_params"] == {"stuck_window": STUCK_WINDOW, "stuck_max_cells": STUCK_MAX_CELLS}
    assert json.loads((tmp_path / "eval.json").read_text())["outcomes"] == out["outcomes"]
    assert out["actions"] is None  # a classical policy
    # A file without the escape columns reads with 0 escape steps and no escape collision.
    header, *lines = (tmp_path / "episodes.csv").read_text().splitlines()
    cut = {header.split(",").index(c) for c in ("escape_steps", "escape_collision")}
    older = tmp_path / "older.csv"
    older.write_text(
        "\n".join(
            ",".join(x for k, x in enumerate(line.split(",")) if k not in cut) for line in [header, *lines]
        )
    )
    assert read_episodes_csv(older) == rows
    assert all(r.escape_steps == 0 and not r.escape_collision for r in rows)


# ---------------------------------------------------------------- greedy vs sampled actions
@pytest.fixture
def idle_checkpoint(tmp_path) -> Path:
    """A PPO checkpoint whose actor ignores the observation: logits (0, 0, 0, 0, 1), so greedy always
    idles and sampling idles with probability e / (4 + e) = 0.405."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["map.height=10", "map.width=10", "fov.size=5", "fov.stack=1"])
    config = OmegaConf.to_container(cfg, resolve=True)
    net = build_network(config["model"], (2, 5, 5), 5)
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.out.bias[IDLE] = 1.0
    payload = {
        "algo": "ppo",
        "model": net.state_dict(),
        "config": config,
        "frames": 0,
        "obs_shape": [2, 5, 5],
    }
    return save_checkpoint(tmp_path / "idle.pt", payload)


def test_sampled_actions_follow_the_policy_distribution_and_greedy_its_argmax(idle_checkpoint):
    env = GridNavEnv(
        world_settings(compose_eval("map.height=8", "map.width=8", "fov.size=5", "fov.stack=1")), 256
    )
    td = env.reset()
    active = torch.ones(256, dtype=torch.bool)
    greedy, _ = load_learned_policy(str(idle_checkpoint), "ppo", "cpu")
    sampled, _ = load_learned_policy(str(idle_checkpoint), "ppo", "cpu", "sample")
    assert (greedy.act(env, td, active) == IDLE).all()
    draws = torch.cat([sampled.act(env, td, active) for _ in range(8)])  # 2048 draws
    freq = torch.bincount(draws, minlength=5).double() / draws.numel()
    p_idle = torch.e / (4 + torch.e)
    assert freq[IDLE] == pytest.approx(p_idle, abs=0.04)
    assert torch.all((freq[:IDLE] - (1 - p_idle) / 4).abs() < 0.04)


def test_eval_actions_greedy_and_sample_through_evaluate(idle_checkpoint, tmp_path):
    base = (
        "policy=ppo",
        f"checkpoint={idle_checkpoint}",
        "eval.episodes=12",
        "eval.num_envs=4",
        "env.max_steps=30",
    )
    greedy = evaluate(compose_eval(*base), tmp_path / "greedy", overrides=list(base), echo=False)
    assert greedy["actions"] == "greedy" and greedy["config"]["eval"]["actions"] == "greedy"
    assert greedy["outcomes"]["timeout_stuck"]["count"] == 12  # it idles at the start, path in view

    runs = []
    for name, torch_seed in (("a", 1), ("b", 2)):
        torch.manual_seed(torch_seed)  # whatever the caller's RNG: evaluate seeds it from eval.seed
        state = torch.get_rng_state()
        out = evaluate(
            compose_eval(*base, "eval.actions=sample"), tmp_path / name, overrides=list(base), echo=False
        )
        assert torch.equal(torch.get_rng_state(), state)  # and leaves the caller's RNG as it was
        assert out["actions"] == "sample"
        runs.append(read_episodes_csv(tmp_path / name / "episodes.csv"))
    assert runs[0] == runs[1]  # same eval.seed, same draws, same episodes
    assert any(r.outcome != "timeout_stuck" for r in runs[0])  # it moves: the actions were sampled


# ---------------------------------------------------------------- the report
def _result(policy: str, outcomes: list[str], **extra) -> dict:
    flags = {
        "success": lambda o: o == "success",
        "collision": lambda o: o.startswith("collision"),
        "timeout": lambda o: o.startswith("timeout"),
    }
    records = [
        EpisodeRecord(
            episode=i,
            seed=1,
            world=i,
            **{k: f(o) for k, f in flags.items()},
            outcome=o,
            steps=10,
            optimal_length=8,
            manhattan=6,
            ret=0.0,
        )
        for i, o in enumerate(outcomes)
    ]
    config = {"map": {"kind": "random", "height": 50, "width": 50}, "env": {"name": "dynamic"}}
    return {
        "policy": policy,
        "checkpoint": None,
        "actions": None,
        **summarize(records),
        "config": config,
        **extra,
    }


def test_report_tables_and_chart_show_the_outcome_breakdown(tmp_path):
    mixed = ["success"] * 6 + ["collision_moving_entered"] * 3 + ["timeout_stuck"]
    results = {
        "a": _result("astar", mixed),
        "b": _result(
            "ppo", ["success"] * 9 + ["timeout_lost"], checkpoint="models/hybrid.pt", actions="sample"
        ),
        "c": {
            k: v for k, v in _result("random", ["collision_static"]).items() if k != "outcomes"
        },  # old file
    }
    for name, data in results.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "eval.json").write_text(json.dumps(data))
    md, png = write_report([tmp_path], tmp_path / "cmp")
    metrics_table, breakdown = md.read_text().split("\n\n")
    assert len(metrics_table.splitlines()) == 2 + 3
    head, _, *rows = breakdown.strip().splitlines()
    cells = [[c.strip() for c in row.strip("|").split("|")] for row in [head, *rows]]
    assert cells.pop(0)[2:] == list(OUTCOMES)
    assert cells[0][:2] == ["astar", "random 50x50, dynamic"]
    lo, hi = wilson_interval(3, 10)
    assert (
        cells[0][2 + OUTCOMES.index("collision_moving_entered")] == f"30.0% [{100 * lo:.1f}, {100 * hi:.1f}]"
    )
    assert cells[0][2 + OUTCOMES.index("timeout_stuck")].startswith("10.0% [")
    assert cells[1][0] == "ppo (hybrid, sampled)"
    assert cells[1][2 + OUTCOMES.index("timeout_lost")].startswith("10.0% [")
    assert cells[2][2:] == ["n/a"] * len(OUTCOMES)  # written before outcomes were classified
    with Image.open(png) as img:
        assert img.format == "PNG"

    # The chart draws each class's share: more entered collisions, more of their colour.
    def colour_pixels(result: dict, name: str) -> int:
        bar_chart([{**result, "label": "x"}], tmp_path / "one.png")
        with Image.open(tmp_path / "one.png") as img:
            rgb = np.asarray(img.convert("RGB")).reshape(-1, 3)
        want = np.array(ImageColor.getrgb(OUTCOME_COLOURS[name]))
        return int((np.abs(rgb.astype(int) - want).sum(1) < 10).sum())

    few = _result("x", ["success"] * 9 + ["collision_moving_entered"])
    many = _result("x", ["success"] * 5 + ["collision_moving_entered"] * 5)
    assert colour_pixels(many, "collision_moving_entered") > 2 * colour_pixels(
        few, "collision_moving_entered"
    )
    assert colour_pixels(many, "success") < colour_pixels(few, "success")
