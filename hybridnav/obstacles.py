"""Moving obstacles: batched motion along A* routes with the paper's conflict rule (torch only).

Each obstacle walks its own route (a shortest path from its start to its goal), one cell per step.
At either end of the route it turns around, so it moves all episode. Before moving it checks the next
cell; the cell is *taken* when

* another obstacle stands on it now,
* the robot stands on it now (obstacles do not know where the robot is going), or
* another obstacle claims the same cell this step (then every claimant is blocked).

A blocked obstacle then, with probability ``p_wait``, stays put and tries again next step; otherwise it
reverses direction (also staying put this step) and heads back along its route. Hence obstacles are
never on a static cell, never share a cell and never pass through each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class ObstacleState:
    """State of K obstacles in N worlds.

    A plain dataclass on purpose, not a ``tensordict`` tensorclass like :class:`hybridnav.worlds.Worlds`:
    :func:`step_obstacles` builds a new one every env step, on the env's hot path, and a tensorclass
    constructor (batch-size checks, a TensorDict underneath) costs about 6 us on a CPU core against
    0.3 us for this one; it has no ``.to`` / indexing / ``cat`` to save either.
    """

    index: torch.Tensor  # (N, K) long, position along the route
    direction: torch.Tensor  # (N, K) long, +1 towards the route's goal, -1 towards its start
    cell: torch.Tensor  # (N, K) long, flat cell = routes[index]


def step_obstacles(
    routes: torch.Tensor | tuple[torch.Tensor, torch.Tensor],
    route_len: torch.Tensor,
    state: ObstacleState,
    robot_cells: torch.Tensor,
    uniform: torch.Tensor,
    p_wait: float,
    num_cells: int,
) -> tuple[ObstacleState, torch.Tensor, torch.Tensor]:
    """Advance every obstacle by one step.

    Args:
        routes: (N, K, R) integer flat cells of each route, or ``(flat, base)``: all routes in one
            1-D tensor and the (N, K) offset of each obstacle's route in it (no per-step copy).
        route_len: (N, K) long number of cells per route (>= 2). A route of cells off the map (an
            inactive slot parked on a cell of its own, :class:`hybridnav.worlds.Worlds`) claims only
            that cell: it never blocks an obstacle on the map.
        state: the obstacles now.
        robot_cells: (N, C) long flat cells the robot stands on (its cell now); obstacles keep out.
        uniform: (N, K) float in [0, 1), one draw per obstacle for the wait-or-reverse choice.
        p_wait: probability that a blocked obstacle waits.
        num_cells: cells of the occupancy grid, above every cell in ``routes`` and ``robot_cells``
            (``H * W``, or ``H * W + 1`` with the parked cell ``H * W`` of inactive slots).

    Returns:
        (new state, blocked (N, K) bool, waited (N, K) bool).
    """
    idx, direction, cell = state.index, state.direction, state.cell
    # Turn around at the ends of the route (not a conflict).
    step = idx + direction
    direction = torch.where(step >= route_len, -1, torch.where(step < 0, 1, direction))
    next_idx = idx + direction
    if isinstance(routes, tuple):
        flat, base = routes
        target = flat[base + next_idx].to(torch.int64)  # (N, K)
    else:
        target = routes.gather(2, next_idx.unsqueeze(2)).squeeze(2).to(torch.int64)

    # One count per cell: 2 where the robot or an obstacle is, +1 per obstacle claiming it. A target
    # is free only if its count is exactly 1 (unoccupied, and no one else wants it).
    grid = torch.zeros(cell.shape[0], num_cells, dtype=torch.uint8, device=cell.device)
    grid.scatter_(1, robot_cells, 2)
    grid.scatter_(1, cell, 2)
    grid.scatter_add_(1, target, torch.ones_like(target, dtype=torch.uint8))
    blocked = grid.gather(1, target) != 1

    waited = blocked & (uniform < p_wait)
    reversed_ = blocked & ~waited
    new_cell = torch.where(blocked, cell, target)
    new_idx = torch.where(blocked, idx, next_idx)
    new_dir = torch.where(reversed_, -direction, direction)
    return ObstacleState(index=new_idx, direction=new_dir, cell=new_cell), blocked, waited


def robot_collides(
    robot_from: torch.Tensor, robot_to: torch.Tensor, obstacles_from: torch.Tensor, obstacles_to: torch.Tensor
) -> torch.Tensor:
    """(N,) bool: the robot's move ``robot_from -> robot_to`` (N,) hits an obstacle moving
    ``obstacles_from -> obstacles_to`` (N, K): it ends on an obstacle's new cell, or the two swap."""
    onto = (obstacles_to == robot_to.unsqueeze(1)).any(1)
    swap = ((obstacles_from == robot_to.unsqueeze(1)) & (obstacles_to == robot_from.unsqueeze(1))).any(1)
    return onto | swap
