"""PPO must learn avoidance: crossing three obstacle lanes needs waiting, and only a policy that reads the
obstacles in its observation gets across.

The world (one static map, 4 x 11) is a Frogger: the robot walks row 1 from S to G and crosses three
one-cell-wide vertical lanes (columns 3, 5 and 7, rows 0-3); a moving obstacle ping-pongs along each
lane. Its route is the whole lane, the robot crosses it at the lane's second cell::

    ###A#B#C###      A, B, C: the top of each lane
    S.........G      the robot's only route (its A* guidance)
    ###.#.#.###
    ###.#.#.###

An obstacle on a lane of 4 cells has 6 phases (cell, direction); the 216 worlds are every combination
of the three lanes' phases. Entering a crossing collides when the lane's obstacle steps onto it in the
same step, which happens at 2 of the 6 phases whatever the arrival time, so every open-loop walker
(one that idles at fixed steps) gets across all three lanes in exactly (4/6)^3 = 8/27 of the worlds
(the static map and start are the same in all of them: only the obstacles tell the worlds apart). A
robot that watches the lane and waits, which is always safe (obstacles never step onto the robot),
gets across in every world. So success well above 30 % means the policy reads the obstacles; ~100 %
means it learnt to wait for a crossing obstacle.

A phase is set by giving the obstacle its ping-pong trajectory unrolled from that phase as its route
(routes are walked from their first cell, and any sequence of 4-adjacent free cells is a route); it
is longer than an episode, so the obstacle never reaches its end. ``env.p_wait=1``: an obstacle that
the robot blocks waits, so it never turns back and leaves its unrolled trajectory.

The learning run trains 15 batches (30k frames) at a constant learning rate of 1e-3 on one thread; with
``algo.lr=1e-9`` the run stays at the untrained policy's level. Fails when learning is broken or when the
observation or the collision signal does not carry the obstacles' motion.
"""

from __future__ import annotations

import itertools
import os

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDictBase

from hybridnav.config import world_settings
from hybridnav.env.grid_env import IDLE, GridNavEnv
from hybridnav.evaluation import AStarFollower, LearnedPolicy, run_episodes
from hybridnav.maps import parse_ascii_map
from hybridnav.rollout.policies import Policy, ReactivePolicy
from hybridnav.training import load_policy, train
from hybridnav.worlds import Worlds, make_world

CONF = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "conf"))

FROGGER = """
    ###A#B#C###
    S.........G
    ###.#.#.###
    ###.#.#.###
"""
MAX_STEPS = 40  # optimal 10 moves; waiting up to 5 steps at each of the three lanes fits easily
ROUTE_CELLS = MAX_STEPS + 2  # longer than any episode: an obstacle never reaches the end of its route

# Small and quick: fov 7 sees all lanes within 3 columns, 2 frames show each obstacle's direction.
WORLD_OVERRIDES = ("fov.size=7", "fov.stack=2", "env.p_wait=1.0", f"env.max_steps={MAX_STEPS}")


def compose_cfg(*overrides: str):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose("config", overrides=[*WORLD_OVERRIDES, *overrides])


def ping_pong(lane: list[tuple[int, int]], index: int, direction: int, length: int) -> list[tuple[int, int]]:
    """The first ``length`` cells visited by an obstacle bouncing between the ends of ``lane`` that starts
    on ``lane[index]`` heading ``direction`` (+1 towards ``lane[-1]``, -1 towards ``lane[0]``)."""
    cells = []
    for _ in range(length):
        cells.append(lane[index])
        if not 0 <= index + direction < len(lane):
            direction = -direction
        index += direction
    return cells


def crossing_worlds() -> Worlds:
    """The 216 FROGGER worlds: every combination of the three obstacles' phases (6 per lane), in a
    fixed order."""
    blocked, marks = parse_ascii_map(FROGGER)
    lanes = []
    for top in "ABC":
        r, c = marks[top]
        lanes.append([(row, c) for row in range(r, blocked.shape[0]) if not blocked[row, c]])
    n = len(lanes[0])
    phases = [(i, 1) for i in range(n - 1)] + [(i, -1) for i in range(n - 1, 0, -1)]  # (cell, direction)
    worlds = [
        make_world(
            blocked,
            marks["S"],
            marks["G"],
            routes=[ping_pong(lane, i, d, ROUTE_CELLS) for lane, (i, d) in zip(lanes, combo, strict=True)],
        )
        for combo in itertools.product(phases, repeat=len(lanes))
    ]
    out = worlds[0]
    for w in worlds[1:]:
        out = Worlds.cat(out, w)
    return out


@pytest.fixture(scope="module")
def worlds() -> Worlds:
    return crossing_worlds()


class WaitThenFollow(AStarFollower):
    """Open loop: idle for the first ``wait`` steps of the episode, then follow the guidance blind."""

    def __init__(self, wait: int) -> None:
        self.wait = wait
        self.name = f"wait{wait}"

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        action = super().act(env, td, active)
        return torch.where(env.steps < self.wait, torch.full_like(action, IDLE), action)


def rates(worlds: Worlds, policy: Policy) -> tuple[float, float, list[int]]:
    """(success rate, collision rate, steps per episode) of ``policy``, one episode on each world."""
    env = GridNavEnv(world_settings(compose_cfg()), num_envs=len(worlds), worlds=worlds)
    records = run_episodes(env, policy, len(worlds)).records
    n = len(records)
    success = sum(r.success for r in records) / n
    return success, sum(r.collision for r in records) / n, [r.steps for r in records]


def test_blind_and_open_loop_walkers_collide_where_a_waiting_robot_gets_across(worlds):
    assert len(worlds) == 216
    success, collision, _ = rates(worlds, AStarFollower())
    assert success == pytest.approx(8 / 27) and collision == pytest.approx(19 / 27)  # blind: 70 % collide
    for wait in range(1, 13):  # two periods of the lanes: no fixed timing gets across more often
        success, collision, _ = rates(worlds, WaitThenFollow(wait))
        assert success == pytest.approx(8 / 27), f"wait={wait}"
        assert collision == pytest.approx(19 / 27), f"wait={wait}"
    # Waiting while an obstacle is on or next to the crossing ahead, reading only the latest frame,
    # gets across everywhere; it had to wait in most worlds.
    success, collision, steps = rates(worlds, ReactivePolicy())
    assert success == 1.0 and collision == 0.0
    assert sum(s > 10 for s in steps) > 0.9 * len(worlds)


TRAIN_OVERRIDES = (
    "train.total_frames=30720",
    "train.num_envs=64",
    "train.frames_per_batch=2048",
    "algo.minibatch_size=512",
    "algo.lr=1e-3",
    "algo.anneal_lr=false",
    "train.eval_every=0",
    "train.eval_episodes=216",  # the greedy evaluation plays each world once
    "train.eval_image=false",
    "train.checkpoint_every=0",
    "train.num_threads=1",
    "train.progress=lines",
)


def test_ppo_learns_to_wait_for_crossing_obstacles(worlds, tmp_path):
    result = train(compose_cfg(*TRAIN_OVERRIDES), tmp_path / "run", worlds=worlds)
    assert result.frames == 30720
    assert result.last_eval_success >= 0.9, f"greedy success {result.last_eval_success:.1%} after training"

    # The saved greedy policy, run by the evaluation runner: it gets across without collisions and,
    # where the blind walker collides, only by waiting.
    policy, _ = load_policy(tmp_path / "run" / "checkpoints" / "last.pt")
    success, collision, steps = rates(worlds, LearnedPolicy(policy, "ppo"))
    assert success >= 0.9 and collision <= 0.05
    assert sum(s > 10 for s in steps) >= 0.5 * len(worlds)


def test_ppo_with_a_near_zero_learning_rate_does_not_learn_to_cross(worlds, tmp_path):
    """The negative control: the same run (trainer, greedy evaluation on the 216 worlds) with a
    near-zero step size stays at the untrained policy's level; one batch (16 updates) shows it."""
    cfg = compose_cfg(*TRAIN_OVERRIDES, "algo.lr=1e-9", "train.total_frames=2048")
    result = train(cfg, tmp_path / "run", worlds=worlds)
    assert result.frames == 2048
    assert result.last_eval_success <= 0.5, f"greedy success {result.last_eval_success:.1%} without learning"
