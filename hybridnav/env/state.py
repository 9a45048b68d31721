"""A read-only snapshot of a :class:`~hybridnav.env.GridNavEnv`'s state: :class:`EnvState`.

What classical policies, the evaluation runner and recorders of episodes read, instead of the env's
internals. Cells are flat (``row * W + col``) unless the name says ``pos`` / ``_rc`` (row, col).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import torch

from hybridnav.maps.cells import cell_to_rc
from hybridnav.worlds import Worlds


@dataclass(frozen=True, eq=False)
class EnvState:
    """The state of N batched envs at the moment :meth:`GridNavEnv.state` was called.

    **Every tensor is a copy** owned by the caller, on the env's device: writing into one never changes
    the env, and stepping the env never changes a snapshot taken before. The per-env fields are copied
    when the snapshot is taken; the per-world fields (marked *lazy*) are gathered from the worlds the envs
    played at that moment on first access, then cached (a cheap snapshot for callers that need only the
    robot and the obstacles).
    """

    height: int  #: H, rows of the map
    width: int  #: W, columns of the map
    pos: torch.Tensor  #: (N, 2) long robot (row, col)
    cell: torch.Tensor  #: (N,) long robot flat cell
    goal: torch.Tensor  #: (N,) long goal flat cell
    world_id: torch.Tensor  #: (N,) long index of each env's world in the env's pool (``env.pool.worlds``)
    path_len: torch.Tensor  #: (N,) long moves on the guidance P_g (the goal's index along it)
    progress: torch.Tensor  #: (N,) long highest guidance index reached this episode (0 at the start)
    best_dist: torch.Tensor  #: (N,) long lowest static goal distance yet (``guidance.replan``; else 0)
    steps: torch.Tensor  #: (N,) long steps taken this episode
    #: (N, K) long flat cells of the moving obstacles; ``H * W`` (on no map) for an inactive slot of a
    #: world with fewer obstacles than K (:class:`~hybridnav.worlds.Worlds`, :attr:`obstacle_active`)
    obstacle_cells: torch.Tensor
    route_len: torch.Tensor  #: (N, K) long cells on each obstacle's route (>= 2; 0 for an inactive slot)
    _worlds: Worlds = field(repr=False)  # the pool at the snapshot; never modified in place

    # ------------------------------------------------------------------ derived
    @property
    def num_envs(self) -> int:
        return int(self.cell.shape[0])

    @property
    def goal_rc(self) -> torch.Tensor:
        """(N, 2) long goal (row, col)."""
        return torch.stack(cell_to_rc(self.goal, self.width), 1)

    @property
    def obstacle_active(self) -> torch.Tensor:
        """(N, K) bool: the slot holds an obstacle on the map (False for inactive slots, all episode)."""
        return self.obstacle_cells < self.height * self.width

    @property
    def obstacle_rc(self) -> torch.Tensor:
        """(N, K, 2) long moving obstacles' (row, col); an inactive slot's is ``(H, 0)``, off the map
        (select with :attr:`obstacle_active`)."""
        return torch.stack(cell_to_rc(self.obstacle_cells, self.width), -1)

    # ------------------------------------------------------------------ per world (lazy)
    @cached_property
    def start(self) -> torch.Tensor:
        """(N,) long robot start flat cell of each env's episode (lazy)."""
        return self._worlds.start[self.world_id]

    @cached_property
    def guidance(self) -> torch.Tensor:
        """(N, L) long flat cells of the guidance P_g, start to goal, padded with the goal (lazy)."""
        return self._worlds.path[self.world_id]

    @cached_property
    def routes(self) -> torch.Tensor:
        """(N, K, R) long flat cells of each obstacle's route, padded with its last cell (lazy); all
        ``H * W`` for an inactive slot. An obstacle walks its route to the end and back
        (:mod:`hybridnav.obstacles`)."""
        return self._worlds.routes[self.world_id]

    @cached_property
    def blocked(self) -> torch.Tensor:
        """(N, H, W) bool static map of each env's world, True on static obstacles (lazy)."""
        return self._worlds.blocked[self.world_id]

    @cached_property
    def goal_dist(self) -> torch.Tensor:
        """(N, H, W) 4-connected moves to the goal on the static map, -1 on static obstacles and cells
        cut off from the goal; int16 (int32 on maps of 2**15 cells or more) (lazy)."""
        return self._worlds.goal_dist[self.world_id]

    def guidance_rc(self, env: int) -> np.ndarray:
        """(L_i + 1, 2) int array: env ``env``'s guidance P_g as (row, col), start to goal."""
        cells = self.guidance[env, : int(self.path_len[env]) + 1].cpu().numpy()
        return np.stack(cell_to_rc(cells, self.width), 1)
