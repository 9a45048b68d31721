"""Classical policies on hand-built scenarios and on small seeded worlds."""

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule

from hybridnav.config import world_settings
from hybridnav.env.grid_env import IDLE, LEFT, RIGHT, UP, GridNavEnv
from hybridnav.evaluation import (
    AStarFollower,
    AStarReplan,
    FieldReplanPolicy,
    FovReplanPolicy,
    LearnedPolicy,
    Policy,
    RandomPolicy,
    evaluate,
    run_episodes,
)
from hybridnav.evaluation.report import label_of
from hybridnav.experts import escape_actions, goal_replan_actions
from hybridnav.maps import parse_ascii_map
from hybridnav.planning import astar
from hybridnav.rollout.escape import FrozenEscape
from hybridnav.rollout.metrics import read_episodes_csv
from hybridnav.worlds import make_world

from conftest import compose_eval


# ---------------------------------------------------------------- hand-built scenarios
def scenario_env(text: str, obstacles: list[tuple[str, str]], fov: int = 15) -> GridNavEnv:
    """A one-env GridNavEnv on one hand-built world: robot S -> G, obstacle k walking a_k -> b_k
    (along the A* route between the two letters)."""
    blocked, marks = parse_ascii_map(text)
    routes = [astar(blocked, marks[a], marks[b]) for a, b in obstacles]
    world = make_world(blocked, marks["S"], marks["G"], routes=routes)
    settings = world_settings(compose_eval(f"fov.size={fov}", "fov.stack=1"))
    return GridNavEnv(settings, num_envs=1, worlds=world)


HEAD_ON = """
    .......
    .......
    SB...AG
    .......
    .......
"""  # the obstacle walks A -> B along the robot's guidance, head on (a unique shortest route)

POCKET = """
    #####B###
    #####.###
    S....A..G
    #########
"""  # the only corridor; the obstacle walks between the corridor cell A and the end B of a pocket
# above it. The robot can pass only while the obstacle is at B, two cells away from the corridor:
# anywhere nearer it could step into A as the robot does.


def test_follower_collides_head_on_and_replanner_avoids():
    env = scenario_env(HEAD_ON, [("A", "B")])
    blind = run_episodes(env, AStarFollower(), 1).records[0]
    assert blind.collision and not blind.success

    env = scenario_env(HEAD_ON, [("A", "B")])
    res = run_episodes(env, AStarReplan(), 1, record=1)
    seen = res.records[0]
    assert seen.success and not seen.collision
    # It really had to deal with the obstacle: at some step it stood next to it.
    trace = res.traces[0]
    gap = np.abs(trace.robot[:, None, :] - trace.obstacles).sum(-1).min()
    assert gap <= 2


def test_replanner_idles_when_no_path_and_ignores_obstacles_outside_the_fov():
    text = POCKET
    for fov, expected in ((15, IDLE), (3, RIGHT)):
        env = scenario_env(text, [("A", "B")], fov=fov)
        td = env.reset()
        policy = AStarReplan()
        policy.reset(env, torch.arange(1))
        action = policy.act(env, td, torch.ones(1, dtype=torch.bool))
        assert int(action[0]) == expected, f"fov={fov}"

    env = scenario_env(text, [("A", "B")], fov=15)
    res = run_episodes(env, AStarReplan(), 1, record=1)
    r = res.records[0]
    assert r.success and not r.collision
    assert r.steps > r.optimal_length  # it waited for the corridor to clear
    robot = res.traces[0].robot
    assert (np.abs(np.diff(robot, axis=0)).sum(1) == 0).any()  # an idle step


def test_replanner_never_collides_in_crowded_worlds():
    cfg = compose_eval(
        "map.height=14",
        "map.width=14",
        "map.static_density=0.1",
        "map.pool_size=24",
        "map.pool_reuse=1",
        "map.prefetch=false",
        "env.dynamic_density=0.06",
        "fov.size=5",
    )
    settings = world_settings(cfg)
    for policy, check in ((AStarFollower(), "blind"), (AStarReplan(), "replan")):
        env = GridNavEnv(settings, num_envs=8)  # the same seeded worlds for both
        records = run_episodes(env, policy, 24).records
        collisions = sum(r.collision for r in records)
        if check == "blind":
            assert collisions > 0  # the worlds are crowded enough to matter
        else:
            assert collisions == 0
            assert sum(r.success for r in records) >= 20


# ---------------------------------------------------------------- through evaluate()
def test_static_astar_succeeds_with_exact_return(tmp_path):
    cfg = compose_eval("env=static", "map.height=12", "map.width=12", "eval.episodes=20", "eval.num_envs=6")
    out = evaluate(cfg, tmp_path, echo=False)
    assert out["success_rate"] == 1.0 and out["collision_rate"] == 0.0
    r = cfg.reward
    rows = read_episodes_csv(tmp_path / "episodes.csv")
    assert [x.episode for x in rows] == list(range(20))
    for row in rows:
        assert row.success and row.steps == row.optimal_length
        assert row.ret == r.r2 * (row.optimal_length - 1) + r.r_terminal
    assert out["detour_percentage"] == 0.0


def test_same_seed_same_episodes_for_every_policy(tmp_path):
    common = ("map.height=10", "map.width=10", "eval.episodes=12", "eval.pool_size=5")
    worlds = {}
    for policy, n_envs in (("astar", 4), ("random", 3), ("astar_replan", 1)):
        cfg = compose_eval(f"policy={policy}", f"eval.num_envs={n_envs}", *common)
        evaluate(cfg, tmp_path / policy, echo=False)
        rows = read_episodes_csv(tmp_path / policy / "episodes.csv")
        worlds[policy] = [(x.episode, x.seed, x.world, x.optimal_length, x.manhattan) for x in rows]
    assert worlds["astar"] == worlds["random"] == worlds["astar_replan"]
    assert [w[1] for w in worlds["astar"]] == [12345] * 5 + [12346] * 5 + [12347] * 2
    # Another eval.seed gives other worlds.
    cfg = compose_eval("eval.seed=99", "eval.num_envs=4", *common)
    evaluate(cfg, tmp_path / "other", echo=False)
    other = [
        (x.world, x.optimal_length, x.manhattan) for x in read_episodes_csv(tmp_path / "other/episodes.csv")
    ]
    assert len(other) == 12 and other != [w[2:] for w in worlds["astar"]]


def test_random_policy_is_reproducible():
    env = GridNavEnv(
        world_settings(compose_eval("map.height=8", "map.width=8", "map.pool_size=4")), num_envs=2
    )
    a = RandomPolicy(5).act(env, env.reset(), torch.ones(2, dtype=torch.bool))
    b = RandomPolicy(5).act(env, env.reset(), torch.ones(2, dtype=torch.bool))
    assert torch.equal(a, b) and a.dtype == torch.int64


def test_learned_policy_adapter_reads_observation_and_returns_ids():
    env = GridNavEnv(
        world_settings(compose_eval("map.height=8", "map.width=8", "map.pool_size=4", "fov.size=3")),
        num_envs=3,
    )
    td = env.reset()
    weights = torch.zeros(5)
    weights[RIGHT] = 1.0

    def always_right(obs):  # (N, C, S, S) -> (N, 5) one-hot scores
        return weights.expand(obs.shape[0], 5).clone()

    one_hot = TensorDictModule(always_right, in_keys=["observation"], out_keys=["action"])
    assert LearnedPolicy(one_hot, "ppo").act(env, td, torch.ones(3, dtype=torch.bool)).tolist() == [RIGHT] * 3
    bad = TensorDictModule(
        lambda obs: torch.zeros(obs.shape[0], 2), in_keys=["observation"], out_keys=["action"]
    )
    with pytest.raises(RuntimeError, match="shape"):
        LearnedPolicy(bad, "ppo").act(env, td, torch.ones(3, dtype=torch.bool))


# ---------------------------------------------------------------- the frozen-obstacle escape
DEADLOCK = """
    ##########
    S...AB...G
    ..........
    ##########
"""  # a corridor two cells wide; the obstacles walk A -> B and B -> A: each wants the other's cell from
# the first step, and a blocked obstacle at the end of its route turns straight back, so neither ever
# moves. The only way past runs beside them, where no replanner steps next to a moving obstacle.


@pytest.mark.parametrize("inner", [AStarReplan, FieldReplanPolicy, FovReplanPolicy])
def test_escape_passes_obstacles_that_block_each_other_for_good(inner):
    env = scenario_env(DEADLOCK, [("A", "B"), ("B", "A")])
    alone = run_episodes(env, inner(), 1, record=1)
    assert alone.records[0].timeout and not alone.records[0].collision
    assert np.array_equal(alone.traces[0].obstacles[0], alone.traces[0].obstacles[-1])  # frozen all along

    env = scenario_env(DEADLOCK, [("A", "B"), ("B", "A")])
    policy = FrozenEscape(inner(), after=5, steps=6)
    escaped = run_episodes(env, policy, 1, record=1).records[0]
    assert escaped.success and not escaped.collision
    assert policy.escape_steps > 0
    assert escaped.escape_steps == policy.escape_steps and alone.records[0].escape_steps == 0
    assert escaped.steps < alone.records[0].steps


def test_escape_leaves_a_policy_alone_while_obstacles_move():
    env = scenario_env(HEAD_ON, [("A", "B")])
    policy = FrozenEscape(AStarReplan(), after=3, steps=6)
    with_escape = run_episodes(env, policy, 1).records[0]
    env = scenario_env(HEAD_ON, [("A", "B")])
    alone = run_episodes(env, AStarReplan(), 1).records[0]
    assert policy.escape_steps == 0 and with_escape.escape_steps == 0
    assert (with_escape.steps, with_escape.success) == (alone.steps, alone.success)


def test_escape_steps_are_counted_per_episode_and_restart_with_each():
    # The record holds the escape steps of its own episode; a reset starts the next episode at 0.
    env = scenario_env(DEADLOCK, [("A", "B"), ("B", "A")])
    policy = FrozenEscape(AStarReplan(), after=5, steps=6)
    records = run_episodes(env, policy, 1).records
    assert policy.escape_steps == records[0].escape_steps > 0
    total = policy.escape_steps
    policy.reset(env, torch.arange(env.num_envs))
    assert int(policy.episode_escape_steps().sum()) == 0 and policy.escape_steps == total
    assert AStarReplan().episode_escape_steps() is None


def test_escape_plans_past_frozen_obstacles_but_not_past_moving_ones():
    s, h = 7, 3
    static = torch.ones(1, s, s, dtype=torch.bool)
    static[:, h - 1 : h + 1] = False  # a corridor of rows 2 and 3, the robot in row 3
    cols = torch.arange(s).view(1, 1, s).expand(1, s, s)
    goal_dist = torch.where(static, -1, 10 - cols)  # the goal lies to the right
    moving = torch.zeros_like(static)
    moving[0, h - 1, h + 1] = moving[0, h - 1, h + 2] = True  # a pair in the other lane, just ahead
    none = torch.zeros_like(static)
    assert int(goal_replan_actions(static, moving, goal_dist)[0]) == IDLE  # held up beside them
    assert int(escape_actions(static, moving, moving, none, goal_dist)[0]) == RIGHT  # past the frozen pair
    avoid = none.clone()
    avoid[0, h, h + 1] = True  # the cell ahead is one the escape stood on: never stepped onto again
    assert int(escape_actions(static, moving, moving, avoid, goal_dist)[0]) != RIGHT
    # A pair that moves keeps its neighbours off limits.
    assert int(escape_actions(static, moving, none, none, goal_dist)[0]) == IDLE


class Cycling(Policy):
    """Right, left, right, ...: a robot that never leaves its two cells (or, ``still``, its one)."""

    name = "cycling"

    def __init__(self, still: bool = False) -> None:
        self.still, self.calls = still, 0

    def act(self, env, td, active):
        self.calls += 1
        action = IDLE if self.still else (RIGHT if self.calls % 2 else LEFT)
        return torch.full((env.num_envs,), action, dtype=torch.int64)


OPEN = """
    ..........
    .S......G.
    ..........
"""

BESIDE = """
    ..........
    .S.A....G.
    ...B......
"""  # the obstacle walks A -> B -> A ... within two cells of both of the robot's cells


@pytest.mark.parametrize("still", [False, True], ids=["two cells", "standing"])
def test_cycle_escape_gets_a_cycling_robot_to_the_goal(still):
    alone = run_episodes(scenario_env(OPEN, []), Cycling(still), 1).records[0]
    assert alone.timeout
    frozen_only = FrozenEscape(Cycling(still), after=5, steps=6)
    assert run_episodes(scenario_env(OPEN, []), frozen_only, 1).records[0].timeout  # nothing frozen near
    policy = FrozenEscape(Cycling(still), after=None, steps=6, cycle=10)
    record = run_episodes(scenario_env(OPEN, []), policy, 1).records[0]
    assert record.success and not record.collision
    assert record.escape_steps >= 6 and record.steps < alone.steps


def test_cycle_escape_leaves_a_robot_alone_beside_a_moving_obstacle():
    policy = FrozenEscape(Cycling(), after=None, steps=6, cycle=5)
    record = run_episodes(scenario_env(BESIDE, [("A", "B")]), policy, 1).records[0]
    assert record.timeout and not record.collision and record.escape_steps == 0


def test_cycle_escape_counts_cells_not_steps():
    # Four cells in turn (right, right, left, left, ...) are not a cycle of at most three.
    class Wide(Cycling):
        def act(self, env, td, active):
            self.calls += 1
            action = RIGHT if (self.calls - 1) % 6 < 3 else LEFT
            return torch.full((env.num_envs,), action, dtype=torch.int64)

    policy = FrozenEscape(Wide(), after=None, steps=6, cycle=10)
    record = run_episodes(scenario_env(OPEN, []), policy, 1).records[0]
    assert record.timeout and record.escape_steps == 0


class IntoTheEdge(Policy):
    """Up, up, ...: the robot on the map's second row hits the edge on its second step; ``driving`` names
    the steps (1, 2) whose action an escape is said to have taken."""

    name = "edge"

    def __init__(self, driving: tuple[int, ...]) -> None:
        self.driving, self.calls = driving, 0

    def act(self, env, td, active):
        self.calls += 1
        return torch.full((env.num_envs,), UP, dtype=torch.int64)

    def escape_driving(self):
        return torch.tensor([self.calls in self.driving])


@pytest.mark.parametrize("driving, expected", [((1, 2), True), ((2,), True), ((1,), False), ((), False)])
def test_a_collision_is_the_escapes_when_the_escape_took_that_step(driving, expected):
    record = run_episodes(scenario_env(OPEN, []), IntoTheEdge(driving), 1).records[0]
    assert record.collision and record.steps == 2
    assert record.escape_collision is expected


def test_cycle_escape_settings_are_checked():
    with pytest.raises(ValueError, match="cycle must be >= 2, got 1"):
        FrozenEscape(Cycling(), after=None, steps=6, cycle=1)
    with pytest.raises(ValueError, match="set after, cycle or both"):
        FrozenEscape(Cycling(), after=None, steps=6)


@pytest.mark.parametrize(
    "overrides, match",
    [
        (("eval.escape_after=0",), r"'eval\.escape_after' must be >= 1, got 0"),
        (("eval.escape_after=5", "eval.escape_steps=0"), r"'eval\.escape_steps' must be >= 1, got 0"),
        (("eval.escape_cycle=1",), r"'eval\.escape_cycle' must be >= 2, got 1"),
    ],
    ids=["after", "steps", "cycle"],
)
def test_bad_escape_settings_are_refused_before_work(tmp_path, overrides, match):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=match):
        evaluate(compose_eval(*overrides), out, echo=False)
    assert not out.exists()


def test_eval_records_the_escape_and_reports_label_it(tmp_path):
    overrides = ("policy=fov_replan", "map.height=12", "map.width=12", "eval.episodes=4", "eval.num_envs=2")
    plain = evaluate(compose_eval(*overrides), tmp_path / "plain", echo=False)
    result = evaluate(compose_eval(*overrides, "eval.escape_after=3"), tmp_path / "escape", echo=False)
    assert result["config"]["eval"]["escape_after"] == 3 and plain["config"]["eval"]["escape_after"] is None
    assert label_of(result) == "fov_replan (escape 3)" and label_of(plain) == "fov_replan"
    rows = read_episodes_csv(tmp_path / "escape" / "episodes.csv")
    assert result["escape_episodes"] == sum(r.escape_steps > 0 for r in rows)
    assert result["escape_episodes_collided"] == sum(r.escape_steps > 0 and r.collision for r in rows)
    assert result["escape_collisions"] == sum(r.escape_collision for r in rows)
    assert "escape_episodes" not in plain
    assert all(r.escape_steps == 0 for r in read_episodes_csv(tmp_path / "plain" / "episodes.csv"))
    cycle = evaluate(compose_eval(*overrides, "eval.escape_cycle=4"), tmp_path / "cycle", echo=False)
    assert label_of(cycle) == "fov_replan (cycle 4)" and "escape_episodes" in cycle
