"""The frozen-obstacle escape: a wrapper that gets any policy out of waits and cycles that never end.

Two moving obstacles can block each other for good (each wants the cell the other stands on, and a
blocked obstacle at the end of its route turns straight back), and a robot held up beside a standing
obstacle it may not pass (every replanner here and the shield keep off the cells next to a moving
obstacle) waits with it until the episode times out. :class:`FrozenEscape` counts, per env and batched,
how long the robot and every moving obstacle have stood on their cells. Once the robot has stood still
``after`` steps with a moving obstacle within two cells and none of those obstacles moved for ``after``
steps, it takes over for ``steps`` steps: :func:`hybridnav.experts.escape_actions` plans towards the goal
with the frozen obstacles in view as walls, so the robot may pass next to them, and with the cells this
escape has stood on as walls too (an obstacle the robot held up may follow into them). Otherwise the
wrapped policy decides. What it reads is what the robot sees: the obstacles in its field of view over
time and the static goal distance the guidance gives.

A memoryless policy can also cycle where nothing holds it up: a greedy policy that sends the robot from
cell A to cell B and from B back to A does so until the episode times out. With ``cycle`` set, the same
escape also starts once the robot has stood on at most :data:`CYCLE_CELLS` cells over the last ``cycle``
steps with no moving obstacle within two cells (standing still there counts too).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from hybridnav.env.grid_env import GridNavEnv
from hybridnav.experts import escape_actions
from hybridnav.rollout.policies import Policy

NEAR = 2  #: an obstacle within this many rows and columns of the robot holds it up
CYCLE_CELLS = 3  #: a robot on at most this many cells over ``cycle`` steps, nothing near it, is cycling


def window_mask(
    cells: torch.Tensor, valid: torch.Tensor, pos: torch.Tensor, width: int, fov: int
) -> torch.Tensor:
    """(N, S, S) bool: the flat map cells ``cells`` (N, M) where ``valid`` (N, M), in the ``fov`` x ``fov``
    window around each robot's (row, col) ``pos`` (N, 2) on a map ``width`` columns wide."""
    n, s, h = cells.shape[0], fov, fov // 2
    dr = cells // width - pos[:, :1]
    dc = cells % width - pos[:, 1:]
    inside = valid & (dr.abs() <= h) & (dc.abs() <= h)
    index = torch.where(inside, (dr + h).clamp(0, s - 1) * s + (dc + h).clamp(0, s - 1), s * s)
    out = torch.zeros(n, s * s + 1, dtype=torch.bool, device=cells.device)
    out.scatter_(1, index, True)
    return out[:, : s * s].view(n, s, s)


class FrozenEscape(Policy):
    """``inner`` with the frozen-obstacle escape (``eval.escape_after`` / ``eval.escape_steps``).

    Args:
        inner: the policy that decides outside escapes.
        after: steps the robot and the obstacles near it must have stood still, >= 1; None: no escape
            from frozen obstacles.
        steps: steps of each escape, >= 1.
        cycle: steps over which a robot on at most :data:`CYCLE_CELLS` cells with no moving obstacle
            within two cells starts an escape too, >= 2 (``eval.escape_cycle``); None: no cycle escape.
    """

    def __init__(self, inner: Policy, after: int | None, steps: int, cycle: int | None = None) -> None:
        if (after is not None and after < 1) or steps < 1:
            raise ValueError(f"FrozenEscape: after and steps must be >= 1, got {after} and {steps}")
        if cycle is not None and cycle < 2:
            raise ValueError(f"FrozenEscape: cycle must be >= 2, got {cycle}")
        if after is None and cycle is None:
            raise ValueError("FrozenEscape: set after, cycle or both")
        self.inner, self.after, self.steps, self.cycle = inner, after, steps, cycle
        self.name = inner.name
        self.batched = inner.batched
        self.escape_steps = 0  #: escape steps taken over all envs and episodes (``taken``: per episode)
        self._n = -1

    def _alloc(self, env: GridNavEnv) -> None:
        n, dev = env.num_envs, env.device
        self._n = n
        self.robot = torch.full((n,), -1, dtype=torch.int64, device=dev)  # cell at the last step
        self.robot_still = torch.zeros(n, dtype=torch.int64, device=dev)
        self.obstacles = env.state().obstacle_cells
        self.obstacles_still = torch.zeros_like(self.obstacles)
        self.left = torch.zeros(n, dtype=torch.int64, device=dev)  # escape steps still to take
        self.stood = torch.full((n, self.steps), -1, dtype=torch.int64, device=dev)  # cells of the escape
        self.taken = torch.zeros(n, dtype=torch.int64, device=dev)  # escape steps in each env's episode
        self.driving = torch.zeros(n, dtype=torch.bool, device=dev)  # the last action was the escape's
        # the robot's cells over the last ``cycle`` steps, newest first; the negative fill counts as
        # ``cycle`` distinct cells, so no cycle is seen before the window holds ``cycle`` real steps
        self._blank = -1 - torch.arange(self.cycle or 1, device=dev).expand(n, -1)
        self.history = self._blank.clone()

    def reset(self, env: GridNavEnv, env_ids: torch.Tensor) -> None:
        self.inner.reset(env, env_ids)
        if self._n != env.num_envs:
            self._alloc(env)
        self.robot[env_ids] = -1
        self.robot_still[env_ids] = 0
        self.obstacles_still[env_ids] = 0
        self.left[env_ids] = 0
        self.stood[env_ids] = -1
        self.taken[env_ids] = 0
        self.driving[env_ids] = False
        self.history[env_ids] = self._blank[env_ids]

    def episode_escape_steps(self) -> torch.Tensor | None:
        return self.taken if self._n > 0 else None

    def escape_driving(self) -> torch.Tensor | None:
        return self.driving if self._n > 0 else None

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        action = self.inner.act(env, td, active)
        if self._n != env.num_envs:
            self._alloc(env)
        state = env.state()
        cell, pos, obstacles = state.cell, state.pos, state.obstacle_cells
        self.robot_still = torch.where(cell == self.robot, self.robot_still + 1, 0)
        self.obstacles_still = torch.where(obstacles == self.obstacles, self.obstacles_still + 1, 0)
        self.robot, self.obstacles = cell, obstacles
        on_map = state.obstacle_active
        dr = obstacles // env.width - pos[:, :1]
        dc = obstacles % env.width - pos[:, 1:]
        near = on_map & (dr.abs() <= NEAR) & (dc.abs() <= NEAR)
        if self.after is not None:
            frozen = on_map & (self.obstacles_still >= self.after)
        else:  # a cycle escape alone keeps off every moving obstacle
            frozen = torch.zeros_like(on_map)
        start = torch.zeros_like(active)
        if self.after is not None:
            start |= (self.robot_still >= self.after) & near.any(1) & (frozen | ~near).all(1)
        if self.cycle is not None:
            self.history = torch.cat([cell.unsqueeze(1), self.history[:, :-1]], 1)
            ordered = self.history.sort(1).values
            cells = 1 + (ordered[:, 1:] != ordered[:, :-1]).sum(1)
            start |= (cells <= CYCLE_CELLS) & ~near.any(1)
        start &= active & (self.left == 0)
        self.left = torch.where(start, self.steps, self.left)
        if self.cycle is not None:  # the cells of the escape do not count towards the next cycle
            self.history = torch.where(start.unsqueeze(1), self._blank, self.history)
        self.stood = torch.where(start.unsqueeze(1), torch.full_like(self.stood, -1), self.stood)
        escaping = active & (self.left > 0)
        self.driving = escaping
        if not bool(escaping.any()):
            return action
        self.stood = torch.where(
            escaping.unsqueeze(1), torch.cat([cell.unsqueeze(1), self.stood[:, :-1]], 1), self.stood
        )
        view = td.get("observation")[:, -2]
        centre = torch.zeros_like(view, dtype=torch.bool)
        centre[:, env.half, env.half] = True
        escape = escape_actions(
            view == 1.0,
            view == env.moving_value,
            window_mask(obstacles, frozen, pos, env.width, env.fov),
            window_mask(self.stood, self.stood >= 0, pos, env.width, env.fov) & ~centre,
            env.window_goal_distance(),
        )
        self.escape_steps += int(escaping.sum())
        self.taken += escaping.long()
        self.left = torch.where(escaping, self.left - 1, self.left)
        return torch.where(escaping, escape, action)
