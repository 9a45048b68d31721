"""Moving obstacles: batched motion along A* routes with the paper's conflict rule (torch only).

Each obstacle walks its own route (a shortest path from its start to its goal), one cell per step.
At either end of the route it turns around, so it moves all episode. Before moving it checks the next
cell; the cell is *taken* when

* another obstacle stands on it now,
* the robot claims it this step (see :func:`step_obstacles`), or
* another obstacle with a lower index claims the same cell this step (lowest index wins).

A blocked obstacle then, with probability ``p_wait``, stays put and tries again next step; otherwise it
reverses direction (also staying put this step) and heads back along its route. Hence obstacles are
never on a static cell, never share a cell and never pass through each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class ObstacleState:
    """State of K obstacles in N worlds."""

    index: torch.Tensor  # (N, K) long, position along the route
    direction: torch.Tensor  # (N, K) long, +1 towards the route's goal, -1 towards its start
    cell: torch.Tensor  # (N, K) long, flat cell = routes[index]


def step_obstacles(
    routes: torch.Tensor,
    route_len: torch.Tensor,
    state: ObstacleState,
    robot_claims: torch.Tensor,
    uniform: torch.Tensor,
    p_wait: float,
) -> tuple[ObstacleState, torch.Tensor, torch.Tensor]:
    """Advance every obstacle by one step.

    Args:
        routes: (N, K, R) long flat cells of each route.
        route_len: (N, K) long number of cells per route (>= 2).
        state: the obstacles now.
        robot_claims: (N, C) long flat cells the robot holds this step (C >= 1); obstacles keep out.
        uniform: (N, K) float in [0, 1), one draw per obstacle for the wait-or-reverse choice.
        p_wait: probability that a blocked obstacle waits.

    Returns:
        (new state, blocked (N, K) bool, waited (N, K) bool).
    """
    idx, direction, cell = state.index, state.direction, state.cell
    # Turn around at the ends of the route (not a conflict).
    at_end = idx + direction >= route_len
    at_start = idx + direction < 0
    direction = torch.where(at_end, -torch.ones_like(direction), direction)
    direction = torch.where(at_start, torch.ones_like(direction), direction)
    next_idx = idx + direction
    target = routes.gather(2, next_idx.unsqueeze(2)).squeeze(2)  # (N, K)

    k = cell.shape[1]
    occupied = (target.unsqueeze(2) == cell.unsqueeze(1)).any(2)  # someone stands there now
    by_robot = (target.unsqueeze(2) == robot_claims.unsqueeze(1)).any(2)
    same = target.unsqueeze(2) == target.unsqueeze(1)  # (N, K, K): [i, j] i and j claim one cell
    lower = torch.ones(k, k, dtype=torch.bool, device=cell.device).tril(-1)  # j < i
    contested = (same & lower).any(2)
    blocked = occupied | by_robot | contested

    waited = blocked & (uniform < p_wait)
    reversed_ = blocked & ~waited
    new_cell = torch.where(blocked, cell, target)
    new_idx = torch.where(blocked, idx, next_idx)
    new_dir = torch.where(reversed_, -direction, direction)
    return ObstacleState(index=new_idx, direction=new_dir, cell=new_cell), blocked, waited
