"""Moving obstacles: invariants over long rollouts and the paper's conflict rule."""

from __future__ import annotations

import torch

from hybridnav.env import make_env
from hybridnav.obstacles import ObstacleState, step_obstacles
from hybridnav.worlds import generate_worlds

from conftest import compose_cfg


def crowded_worlds(count=32, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return generate_worlds(count, 40, gen, height=16, width=16, density=0.15), gen


def test_two_obstacles_claiming_one_free_cell_are_both_blocked():
    # 0 -> 1 and 2 -> 1 on a row of cells; 4 walks alone into 5
    routes = torch.tensor([[[0, 1, 0], [2, 1, 2], [4, 5, 4]]])
    state = ObstacleState(
        index=torch.zeros(1, 3, dtype=torch.int64),
        direction=torch.ones(1, 3, dtype=torch.int64),
        cell=torch.tensor([[0, 2, 4]]),
    )
    new, blocked, waited = step_obstacles(
        routes, torch.full((1, 3), 3), state, torch.tensor([[9]]), torch.zeros(1, 3), 0.9, 16
    )
    assert blocked.tolist() == [[True, True, False]] and waited.tolist() == [[True, True, False]]
    assert new.cell.tolist() == [[0, 2, 5]]


def test_invariants_and_wait_frequency_over_long_rollouts():
    worlds, gen = crowded_worlds()
    n, k = len(worlds), worlds.num_obstacles
    state = ObstacleState(
        index=torch.zeros(n, k, dtype=torch.int64),
        direction=torch.ones(n, k, dtype=torch.int64),
        cell=worlds.routes[:, :, 0].clone(),
    )
    robot = worlds.start.unsqueeze(1)  # a robot that stays on its start cell
    blocked_total = waited_total = 0
    moved_any = torch.zeros(n, k, dtype=torch.bool)
    for _ in range(400):
        u = torch.rand(n, k, generator=gen)
        new, blocked, waited = step_obstacles(worlds.routes, worlds.route_len, state, robot, u, 0.9, 256)
        # never on a static cell
        assert not worlds.blocked.view(n, -1).gather(1, new.cell).any()
        # never two in one cell
        srt = new.cell.sort(1).values
        assert not (srt[:, 1:] == srt[:, :-1]).any()
        # never passing through each other (swap) and never onto the robot
        swap = (new.cell.unsqueeze(2) == state.cell.unsqueeze(1)) & (
            new.cell.unsqueeze(1) == state.cell.unsqueeze(2)
        )
        swap &= ~torch.eye(k, dtype=torch.bool)
        assert not swap.any()
        assert not (new.cell == robot).any()
        # one cell per step along the route, or staying put exactly when blocked
        step = (new.cell // 16 - state.cell // 16).abs() + (new.cell % 16 - state.cell % 16).abs()
        assert ((step == 1) == ~blocked).all() and ((step == 0) == blocked).all()
        assert torch.equal(worlds.routes.gather(2, new.index.unsqueeze(2)).squeeze(2), new.cell)
        blocked_total += int(blocked.sum())
        waited_total += int(waited.sum())
        moved_any |= ~blocked
        state = new
    assert blocked_total > 2000  # a crowded map: conflicts are frequent
    rate = waited_total / blocked_total
    assert abs(rate - 0.9) < 0.02, rate
    assert moved_any.float().mean() > 0.8  # most keep moving (some jam for good behind the parked robot)


def test_blocked_obstacle_reverses_with_probability_one_minus_p_wait():
    routes = torch.tensor([[[0, 1, 2, 3], [1, 2, 3, 4]]])  # obstacle 1 stands where 0 wants to go
    route_len = torch.tensor([[4, 4]])
    state = ObstacleState(
        index=torch.tensor([[0, 0]]), direction=torch.tensor([[1, -1]]), cell=torch.tensor([[0, 1]])
    )
    robot = torch.tensor([[9]])
    # obstacle 1 at index 0 heading back turns around (route start) and targets 2: free; obstacle 0 blocked
    new, blocked, waited = step_obstacles(
        routes, route_len, state, robot, torch.tensor([[0.95, 0.0]]), 0.9, 16
    )
    assert blocked.tolist() == [[True, False]] and waited.tolist() == [[False, False]]
    assert new.direction.tolist() == [[-1, 1]] and new.cell.tolist() == [[0, 2]]
    new, blocked, waited = step_obstacles(
        routes, route_len, state, robot, torch.tensor([[0.5, 0.0]]), 0.9, 16
    )
    assert waited.tolist() == [[True, False]] and new.direction.tolist() == [[1, 1]]


def test_obstacles_turn_around_at_the_end_of_their_route():
    routes = torch.tensor([[[0, 1, 2]]])
    state = ObstacleState(index=torch.tensor([[0]]), direction=torch.tensor([[1]]), cell=torch.tensor([[0]]))
    cells = []
    for _ in range(6):
        state, _, _ = step_obstacles(
            routes, torch.tensor([[3]]), state, torch.tensor([[9]]), torch.zeros(1, 1), 0.9, 16
        )
        cells.append(int(state.cell))
    assert cells == [1, 2, 1, 0, 1, 2]


def test_env_obstacles_respect_invariants_with_the_robot_moving():
    env = make_env(
        compose_cfg("map.pool_size=8", "map.height=20", "map.width=20", "env.dynamic_density=0.08"), 16
    )
    td = env.reset()
    gen = torch.Generator().manual_seed(1)
    for _ in range(150):
        td["action"] = torch.randint(0, 5, (16,), generator=gen)
        out, td = env.step_and_maybe_reset(td)
        cells = env.obstacles.cell
        srt = cells.sort(1).values
        assert not (srt[:, 1:] == srt[:, :-1]).any()
        static = env.worlds.blocked[env.world_id].view(16, -1)
        assert not static.gather(1, cells).any()
        alive = ~out["next", "done"].squeeze(1)
        # a robot that is still running never shares a cell with an obstacle
        robot = env.robot_cell()
        assert not ((cells == robot.unsqueeze(1)).any(1) & alive).any()
