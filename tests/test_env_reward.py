"""Each case of Eq. 1 (under hybridnav's reading) and each collision rule, on hand-written maps."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from hybridnav.env import make_env
from hybridnav.env.grid_env import DOWN, IDLE, LEFT, RIGHT, UP
from hybridnav.maps import parse_ascii_map
from hybridnav.worlds import make_world

from conftest import settings

R1, R2, R3, RC, RT = -1.0, 10.0, 4.0, -100.0, 100.0


def scenario(text, routes=(), path=None, overrides=()):
    blocked, marks = parse_ascii_map(text)
    cell = {k: v for k, v in marks.items()}
    routes = [[cell[c] if isinstance(c, str) else c for c in r] for r in routes]
    if path is not None:
        path = [cell[c] if isinstance(c, str) else c for c in path]
    world = make_world(blocked, marks["S"], marks["G"], routes=routes, path=path)
    env = make_env(settings(*overrides), num_envs=1, worlds=world)
    env.reset()
    return env


def act(env, a):
    out = env.step(TensorDict({"action": torch.tensor([a])}, batch_size=[1]))["next"]
    return (
        out["reward"].item(),
        out["terminated"].item(),
        out["truncated"].item(),
        out["success"].item(),
        out["collision"].item(),
    )


ROW = """
S....G
"""

OPEN = """
......
S...G.
......
"""
OPEN_PATH = [(1, 0), (1, 1), (1, 2), (1, 3), (1, 4)]


def test_step_along_guidance_pays_r2_and_goal_pays_terminal():
    env = scenario(ROW, overrides=["env=static"])
    assert [act(env, RIGHT)[0] for _ in range(4)] == [R2, R2, R2, R2]
    reward, term, trunc, success, collision = act(env, RIGHT)
    assert (reward, term, trunc, success, collision) == (RT, True, False, True, False)


def test_revisiting_and_idling_on_paid_cells_pay_r1():
    env = scenario(ROW, overrides=["env=static"])
    assert act(env, RIGHT)[0] == R2  # onto index 1
    assert act(env, IDLE)[0] == R1  # idle on a paid cell
    assert act(env, LEFT)[0] == R1  # back onto the start (paid)
    assert act(env, RIGHT)[0] == R1  # index 1 again: already paid
    assert act(env, RIGHT)[0] == R2  # index 2 straight from the furthest cell: along the guidance
    assert env.progress.item() == 2


def test_off_path_step_pays_r1_and_rejoin_pays_r1_plus_ne_r3():
    env = scenario(OPEN, path=OPEN_PATH, overrides=["env=static"])
    assert act(env, UP)[0] == R1  # off the path
    assert act(env, RIGHT)[0] == R1
    assert act(env, RIGHT)[0] == R1
    # back onto index 2 after leaving at index 0: N_e = 2
    assert act(env, DOWN)[0] == R1 + 2 * R3
    assert act(env, RIGHT)[0] == R2  # and onwards along the path
    assert act(env, RIGHT)[0] == RT


def test_rejoin_on_the_next_cell_after_a_detour_counts_one_cell():
    env = scenario(OPEN, path=OPEN_PATH, overrides=["env=static"])
    act(env, UP)
    act(env, RIGHT)
    assert act(env, DOWN)[0] == R1 + 1 * R3


def test_rejoin_on_a_paid_cell_is_r1_and_no_reward_can_be_farmed():
    env = scenario(OPEN, path=OPEN_PATH, overrides=["env=static"])
    assert act(env, RIGHT)[0] == R2
    assert act(env, RIGHT)[0] == R2  # progress 2
    assert act(env, UP)[0] == R1
    assert act(env, LEFT)[0] == R1
    assert act(env, DOWN)[0] == R1  # onto index 1: paid
    total = 0.0
    for _ in range(20):  # shuttle on and off the paid part of the path
        total += act(env, UP)[0] + act(env, DOWN)[0]
    assert total == 40 * R1


def test_guidance_reward_off_keeps_only_r1_terminal_and_collision():
    env = scenario(OPEN, path=OPEN_PATH, overrides=["env=static", "guidance=off"])
    assert act(env, RIGHT)[0] == R1  # along the path: no r2
    assert act(env, UP)[0] == R1
    assert act(env, RIGHT)[0] == R1
    assert act(env, DOWN)[0] == R1  # rejoin: no bonus
    assert act(env, RIGHT)[0] == R1
    assert act(env, RIGHT)[0] == RT


@pytest.mark.parametrize("action", [UP, LEFT])
def test_moving_off_the_map_is_a_collision(action):
    env = scenario(ROW, overrides=["env=static"])
    reward, term, trunc, success, collision = act(env, action)
    assert (reward, term, trunc, success, collision) == (RC, True, False, False, True)


def test_moving_into_a_static_obstacle_is_a_collision():
    env = scenario(
        """
        S.#
        .G.
        """,
        path=[(0, 0), (1, 0), (1, 1)],
        overrides=["env=static"],
    )
    assert act(env, RIGHT)[0] == R1
    reward, term, _, success, collision = act(env, RIGHT)
    assert (reward, term, success, collision) == (RC, True, False, True)


def test_collision_can_keep_the_episode_going_g2rl_variant():
    env = scenario(ROW, overrides=["env=static", "env.collision_ends_episode=false"])
    reward, term, trunc, success, collision = act(env, UP)
    assert (reward, term, trunc, success, collision) == (RC, False, False, False, True)
    assert env.pos.tolist() == [[0, 0]]  # stayed put
    assert act(env, RIGHT)[0] == R2  # and carries on


# Two obstacles facing each other in a corridor block each other for good (p_wait = 1).
JAM = """
S.AB.G
"""


def test_stepping_onto_a_waiting_obstacle_is_a_collision():
    env = scenario(JAM, routes=[["A", "B"], ["B", "A"]], overrides=["env=dynamic", "env.p_wait=1.0"])
    assert act(env, RIGHT)[0] == R2
    assert env.obstacles.cell.tolist() == [[2, 3]]  # jammed
    reward, term, _, success, collision = act(env, RIGHT)
    assert (reward, term, success, collision) == (RC, True, False, True)


def test_robot_and_obstacle_entering_the_same_cell_collide():
    # the obstacle walks from A towards S; robot and obstacle both step onto (0, 2)
    env = scenario("S..A.G", routes=[["A", (0, 2), (0, 1), "S"]], overrides=["env=dynamic"])
    assert act(env, RIGHT)[0] == R2  # robot (0, 1); obstacle (0, 3) -> (0, 2)
    assert env.obstacles.cell.tolist() == [[2]]
    env2 = scenario("S..A.G", routes=[["A", (0, 2), (0, 1), "S"]], overrides=["env=dynamic"])
    act(env2, IDLE)  # obstacle to (0, 2), robot stays on S
    reward, term, _, success, collision = act(env2, RIGHT)  # both head for (0, 1)
    assert env2.obstacles.cell.tolist() == [[1]]
    assert (reward, term, success, collision) == (RC, True, False, True)


def test_obstacles_see_where_the_robot_is_not_where_it_goes():
    # robot on (0, 1) steps right to (0, 2); the obstacle on (0, 3) heads for (0, 2) too: collision.
    # Had the robot stayed, the obstacle would have taken (0, 2) beside it without a collision.
    env = scenario("S.A..G", routes=[[(0, 3), "A", (0, 1)]], overrides=["env=dynamic"])
    assert act(env, RIGHT)[0] == R2
    reward, term, *_ = act(env, RIGHT)
    assert env.obstacles.cell.tolist() == [[2]]
    assert (reward, term) == (RC, True)


def test_swap_is_a_collision():
    from hybridnav.obstacles import robot_collides

    # robot 1 -> 2 while an obstacle goes 2 -> 1; a second env where the obstacle goes 2 -> 3
    hit = robot_collides(
        torch.tensor([1, 1]), torch.tensor([2, 2]), torch.tensor([[2], [2]]), torch.tensor([[1], [3]])
    )
    assert hit.tolist() == [True, False]
    # ending on a cell an obstacle moves onto, or stays on
    hit = robot_collides(
        torch.tensor([0, 0]), torch.tensor([1, 1]), torch.tensor([[2], [1]]), torch.tensor([[1], [1]])
    )
    assert hit.tolist() == [True, True]


def test_obstacles_never_step_onto_the_robot():
    env = scenario("S..A.G", routes=[["A", (0, 2), (0, 1), "S"]], overrides=["env=dynamic", "env.p_wait=1.0"])
    for _ in range(10):
        _, term, *_ = act(env, IDLE)
        assert not term
        assert env.obstacles.cell[0, 0].item() != 0
    assert env.obstacles.cell.tolist() == [[1]]  # waiting next to the robot


def test_without_collision_termination_the_robot_stays_and_carries_on():
    env = scenario(
        JAM,
        routes=[["A", "B"], ["B", "A"]],
        overrides=["env=dynamic", "env.collision_ends_episode=false", "env.p_wait=1.0"],
    )
    act(env, RIGHT)  # robot at (0, 1), beside the jammed pair
    reward, term, _, _, collision = act(env, RIGHT)  # onto the waiting obstacle
    assert (reward, term, collision) == (RC, False, True)
    assert env.pos.tolist() == [[0, 1]] and env.obstacles.cell.tolist() == [[2, 3]]
    assert act(env, IDLE)[0] == R1  # and the episode goes on


def test_truncation_is_not_termination():
    env = scenario(ROW, overrides=["env=static", "env.max_steps=3"])
    outs = [act(env, IDLE) for _ in range(3)]
    assert [o[1] for o in outs] == [False, False, False]
    assert [o[2] for o in outs] == [False, False, True]


def test_a_star_follower_return_matches_eq1():
    env = scenario(
        """
        S..#....
        .#.#.##.
        .#...#G.
        """,
        overrides=["env=static"],
    )
    path = env.guidance_path(0)
    moves = {(-1, 0): UP, (1, 0): DOWN, (0, -1): LEFT, (0, 1): RIGHT}
    total, steps = 0.0, 0
    for a, b in zip(path[:-1], path[1:], strict=True):
        reward, term, *_ = act(env, moves[tuple((b - a).tolist())])
        total += reward
        steps += 1
    length = len(path) - 1
    assert term and steps == length
    assert total == R2 * (length - 1) + RT
