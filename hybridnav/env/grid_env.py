"""The batched grid world of the paper as a native TorchRL environment."""

from __future__ import annotations

import functools
from dataclasses import fields
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from hybridnav.config import FovSettings, WorldSettings, as_range, obs_shape, world_settings
from hybridnav.env.encoding import BLOCKED, encode_worlds
from hybridnav.env.pool import WorldPool
from hybridnav.env.reward import descent_reward, guidance_reward
from hybridnav.env.state import EnvState
from hybridnav.maps import cell_to_rc, load_movingai, rc_to_cell
from hybridnav.obstacles import ObstacleState, robot_collides, step_obstacles
from hybridnav.worlds import Worlds, parked_cell

# Action ids and their (d_row, d_col).
UP, DOWN, LEFT, RIGHT, IDLE = range(5)
ACTION_NAMES = ("up", "down", "left", "right", "idle")
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))

# Observation values (documented contract).
FREE = 0.0
STATIC = 1.0  # static obstacle or outside the map
MOVING = FovSettings.moving_value  # moving obstacle (fov.moving_value; this is its default)
PATH_AHEAD = 1.0  # guidance cell not reached yet
PATH_DONE = 0.5  # guidance cell already reached (paid); not used with guidance.replan
GOAL = 2.0  # the goal, shown with or without guidance


class GridNavEnv(EnvBase):
    """N grid worlds with static and moving obstacles, stepped together (``batch_size == [N]``).

    **Worlds.** Each episode runs on a world: a static H x W map (random with ``map.static_density``, or a
    MovingAI file), a robot start and goal in one connected component, the global guidance P_g (a shortest
    4-connected path on the static map, what A* returns), and ``round(env.dynamic_density * H * W)`` moving
    obstacles with their own start, goal and shortest route. With a ``[lo, hi]`` range for
    ``env.dynamic_density`` each world draws its density uniformly in it, so worlds differ in their obstacle
    count k_i; the env keeps K = ``round(hi * H * W)`` obstacle slots per world (``num_obstacles``) and a
    world's slots beyond k_i are inactive: parked on the cell ``H * W``
    (:func:`hybridnav.worlds.parked_cell`), they are never shown, never collide, never block an obstacle and
    never mask an action. Worlds are generated in bulk into a pool of ``map.pool_size``; a reset copies the
    next world of the pool. Each world serves ``map.pool_reuse`` episodes, then a fresh pool is generated
    (when it is needed, on ``map.workers`` threads, or with ``map.prefetch_thread`` in a background thread
    while the previous one is played; the same worlds either way). Given ``worlds`` form a fixed pool
    instead, played in order and cycling. The pool is :attr:`pool`, a :class:`~hybridnav.env.pool.WorldPool`
    (read its ``size``, ``fixed`` and ``generation``).

    **Action** ``"action"``: ``Categorical(5)``, shape (N,): 0 Up, 1 Down, 2 Left, 3 Right, 4 Idle.

    **Action mask** ``"action_mask"``: bool (N, 5), True where the action is allowed, in every output
    (reset and step) and in the observation spec, unless ``env.action_mask = none`` (the paper: no such
    key). ``static`` masks moves into a static obstacle or off the map (the robot knows its static map).
    ``shield`` also masks moves into a cell a moving obstacle inside the S x S field of view could be on
    after the step: a cell it stands on (it may wait) or a 4-neighbour of one (it may move there). Idle is
    never masked: obstacles never enter the robot's cell. So an agent taking only allowed actions never
    hits a static cell and, with ``shield`` and S >= 5, never a moving obstacle (one that could reach a
    cell next to the robot is at most 2 cells away, so in view). The mask describes the state the output
    shows, i.e. the choice of the next step. It only informs the policy (a masked actor, see
    :mod:`hybridnav.models.actors`): a masked action sent to :meth:`step` still executes, with its
    usual consequences.

    **Observation** ``"observation"``: float32 (N, 2 * N_t, S, S), S = ``fov.size``, N_t =
    ``fov.stack``; the last N_t frames, oldest first, each two channels centred on the robot:

    * channel 2t, the field of view: 0 free, 1 static obstacle or outside the map, ``fov.moving_value``
      (2 by default) moving obstacle;
    * channel 2t + 1, the guidance P_l: 1 a guidance cell not reached yet, 0.5 one already reached,
      2 the goal, 0 elsewhere. With ``guidance.observe = false`` only the goal (2) is shown.
      With ``guidance.replan = true`` the guidance is re-anchored at the robot every frame: 1 marks the
      cells of the shortest static path from the robot's own cell (its cell included) to the goal,
      found by descent on the goal's static distance field (neighbours tried up, down, left, right:
      the same tie-break as the stored P_g, so at the start it is P_g), its first ``2 * (S - 1)`` moves
      wherever they fall in the window; 2 the goal; 0.5 never appears (there is no "reached" part of
      a path that starts at the robot). A robot that leaves P_g is never lost: its path is in view.
      With ``guidance.field = true`` (which needs ``replan``) the channel shows the goal's static
      distance field instead of a path: ``(d(robot) - d(cell)) / (2 (S - 1))`` clipped to [-1, 1]
      for each cell (positive: closer to the goal than the robot), -1 on static cells, outside the map
      and on cells cut off from the goal; the same in every frame of a robot that does not move.
      With ``guidance.field_goal = true`` as well, the goal's own cell shows 2 instead.

    After a reset all N_t frames equal the first one. Also in every output: ``"success"`` and
    ``"collision"``, bool (N, 1), what ended (or happened in) the last step.

    **Reward** ``"reward"`` (N, 1), Eq. 1 as read in :mod:`hybridnav.env.reward`: r_collision,
    r_terminal, r2 for a step onto the next guidance cell, r1 + N_e * r3 for rejoining the path
    N_e cells further on, r1 otherwise (off the path, on a paid cell, idle). With ``guidance.replan``
    the guidance term reads "the next guidance cell" as one move closer to the goal than ever before
    this episode: r2 for a step that reaches a new minimum static distance to the goal, r1 otherwise
    (so walking back and forth pays r1); r_collision and r_terminal as above.

    **Dynamics.** The robot and the obstacles move at the same time. Obstacles decide on the state at
    the start of the step (:mod:`hybridnav.obstacles`): the robot's cell counts as taken, so they
    never step onto the robot, but they do not know where it is going. A collision is a move into a
    static obstacle or off the map, ending on a cell an obstacle occupies after the step (one that
    stayed, or one that moved into the same cell) or swapping cells with an obstacle (which the
    conflict rule already prevents; :func:`hybridnav.obstacles.robot_collides` checks it anyway).
    With ``env.collision_ends_episode`` (default) it terminates the episode; else the robot stays
    where it was (a cell no obstacle can have entered), is paid r_collision and carries on.

    **Termination.** ``terminated`` on the goal or a collision (when collisions end episodes);
    ``truncated`` once ``env.max_steps`` steps have passed (default H * W, more than any simple path,
    so an A* follower always finishes). ``done = terminated | truncated``.

    **Seeding.** All randomness comes from one ``torch.Generator`` owned by the env; ``set_seed(s)``
    reseeds it and regenerates the pool, so the same seed and actions give the same rollout.

    **State.** :meth:`state` returns a read-only snapshot, an :class:`~hybridnav.env.state.EnvState`
    (a frozen dataclass): per env the robot's cell (flat ``cell`` and ``pos`` (row, col)), ``goal``,
    ``start``, the guidance P_g (``guidance``, ``path_len``), ``progress`` along it, ``best_dist`` (with
    ``guidance.replan``), ``steps``, the moving obstacles' cells (``H * W`` for an inactive slot; see
    ``obstacle_active``), routes and route lengths (0 for an inactive slot), the static
    map ``blocked``, the goal distance field ``goal_dist`` and the ``world_id`` in the pool. Its
    tensors are copies: writing into them never changes the env, and later steps never change them.
    Classical policies, the evaluation runner and episode recorders read the env only through it (and
    :meth:`window_guidance_index`, :meth:`action_mask` and the configuration attributes ``num_envs``,
    ``height``, ``width``, ``fov``, ``half``, ``num_obstacles``, ``max_steps``, ``moving_value``,
    ``settings``). The other attributes (``pos``, ``obstacles``, ``progress``, ...) are internals: they
    are replaced or written in place as the env steps.
    """

    batch_locked = True

    def __init__(
        self,
        settings: WorldSettings,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        worlds: Worlds | None = None,
    ):
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        device = torch.device(device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device {device} requested but CUDA is not available")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.pool: WorldPool | None = None  # set once the settings are checked (close() may come first)
        self.settings = settings
        s = settings
        self.num_envs = num_envs
        self.fixed_map = None
        if worlds is not None:
            self.height, self.width = worlds.blocked.shape[1:]
        elif s.map.kind == "movingai":
            self.fixed_map = load_movingai(s.map.path)
            self.height, self.width = self.fixed_map.shape
        else:
            self.height, self.width = s.map.height, s.map.width
        h, w = self.height, self.width
        if worlds is not None:
            self.num_obstacles = worlds.num_obstacles
        else:  # the slots per world: the obstacles of the densest world of a [lo, hi] range
            self.num_obstacles = int(round(as_range(s.env.dynamic_density)[1] * h * w))
        self.max_steps = s.env.max_steps if s.env.max_steps is not None else h * w
        self._parked = parked_cell(h, w)  # the cell of inactive obstacle slots, past the map's last
        self.fov = s.fov.size
        self.half = self.fov // 2
        self.hp, self.wp = h + 2 * self.half, w + 2 * self.half
        if worlds is not None:
            free_cells = h * w
        elif self.fixed_map is not None:
            free_cells = int((~self.fixed_map).sum())
        elif s.map.kind == "random" and s.map.size is None:
            free_cells = h * w - int(round(as_range(s.map.static_density)[1] * h * w))
        else:  # structured families: the world generator reports a map too small for the obstacles
            free_cells = h * w
        need = 2 + 2 * self.num_obstacles
        if free_cells < need:
            where = f"map file {s.map.path}" if self.fixed_map is not None else f"map {h}x{w}"
            raise ValueError(
                f"{where} has {free_cells} free cells, fewer than the {need} needed for start, goal and "
                f"{self.num_obstacles} moving obstacles (env.dynamic_density={s.env.dynamic_density})"
            )

        # Window offsets into the padded grid, (S*S,) long.
        dr = torch.arange(self.fov, device=device)
        self._win = (dr.view(-1, 1) * self.wp + dr.view(1, -1)).reshape(-1).to(torch.int32)
        self._moves = torch.tensor(MOVES, dtype=torch.int64, device=device)
        lut = (FREE, PATH_DONE, PATH_AHEAD, GOAL) if s.guidance.observe else (FREE, FREE, FREE, GOAL)
        self._guide_lut = torch.tensor(lut, dtype=torch.float32, device=device)
        self.moving_value = float(s.fov.moving_value)  # view value of a moving obstacle (MOVING by default)
        self._replan = s.guidance.replan
        self._replan_moves = 2 * (self.fov - 1)  # moves of the re-anchored path walked per frame
        self._field = s.guidance.field  # show the goal distance field (its scale: _replan_moves)
        self._field_goal = s.guidance.field_goal  # and the goal's cell as 2
        self._make_specs()
        self.rng = torch.Generator(device=device)  # all randomness: the pool's draws and the obstacles'
        self.rng.manual_seed(s.seed)
        self.pool = WorldPool(
            s,
            self.rng,
            height=h,
            width=w,
            num_obstacles=self.num_obstacles,
            fixed_map=self.fixed_map,
            device=device,
            worlds=worlds,
            encode=functools.partial(encode_worlds, half=self.half, replan=self._replan),
        )
        self._use_encoding()
        self._alloc_state()

    # ------------------------------------------------------------------ set-up
    def _make_specs(self) -> None:
        n = self.num_envs
        self.observation_spec = Composite(
            observation=Bounded(
                low=min(-1.0, self.moving_value),
                high=max(2.0, self.moving_value),
                shape=(n, *obs_shape(self.settings)),
                dtype=torch.float32,
                device=self.device,
            ),
            success=Binary(n=1, shape=(n, 1), dtype=torch.bool, device=self.device),
            collision=Binary(n=1, shape=(n, 1), dtype=torch.bool, device=self.device),
            shape=(n,),
            device=self.device,
        )
        if self.settings.env.action_mask != "none":
            self.observation_spec["action_mask"] = Binary(
                n=5, shape=(n, 5), dtype=torch.bool, device=self.device
            )
        self.action_spec = Categorical(5, shape=(n,), dtype=torch.int64, device=self.device)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            shape=(n,),
            device=self.device,
        )

    def close(self, *args: Any, **kwargs: Any) -> None:
        if self.pool is not None:
            self.pool.close()  # stops the background thread (map.prefetch_thread), if any
        super().close(*args, **kwargs)

    @property
    def worlds(self) -> Worlds:
        """The pool's worlds (``self.pool.worlds``); index them with :attr:`world_id`. Env internals:
        outside :mod:`hybridnav.env` read :meth:`state` instead."""
        return self.pool.worlds

    @property
    def pool_generation(self) -> int:
        """Pools generated so far (``self.pool.generation``)."""
        return self.pool.generation

    def _use_encoding(self) -> None:
        """Point the step's flat arrays at the pool's encoding (:mod:`hybridnav.env.encoding`, built with the
        pool, where the pool is generated): ``_grid_flat`` (P * Hp * Wp,) guidance index / BLOCKED per padded
        cell, ``_routes_flat`` (P * K * R,), and with ``guidance.replan`` ``_dist_flat`` (goal distances)
        and ``_succ_flat`` (int32 flat padded index of each cell's descent successor)."""
        enc = self.pool.encoding
        self._grid_flat = enc.grid.reshape(-1)
        self._routes_flat = enc.routes.reshape(-1)
        self._route_stride = enc.routes.shape[2]
        if self._replan:
            self._dist_flat = enc.dist.reshape(-1)
            here = torch.arange(self._dist_flat.numel(), dtype=torch.int32, device=self.device)
            self._succ_flat = here + enc.step.reshape(-1)

    def _alloc_state(self) -> None:
        n, k, dev = self.num_envs, self.num_obstacles, self.device
        self.world_id = torch.zeros(n, dtype=torch.int64, device=dev)  # index into self.pool.worlds
        self.pos = torch.zeros(n, 2, dtype=torch.int64, device=dev)  # (row, col)
        self.goal = torch.zeros(n, dtype=torch.int64, device=dev)  # flat cell
        self.path_len = torch.ones(n, dtype=torch.int64, device=dev)  # moves on the guidance
        self.progress = torch.zeros(n, dtype=torch.int64, device=dev)  # highest guidance index reached
        self.best_dist = torch.zeros(n, dtype=torch.int64, device=dev)  # replan: lowest goal distance yet
        self.steps = torch.zeros(n, dtype=torch.int64, device=dev)
        self.route_len = torch.full((n, k), 2, dtype=torch.int64, device=dev)  # cells per route
        self.route_base = torch.zeros(n, k, dtype=torch.int64, device=dev)  # offsets into the routes
        self.obstacles = ObstacleState(
            index=torch.zeros(n, k, dtype=torch.int64, device=dev),
            direction=torch.ones(n, k, dtype=torch.int64, device=dev),
            cell=torch.zeros(n, k, dtype=torch.int64, device=dev),
        )
        self.frames = torch.zeros(n, self.settings.fov.stack, 2, self.fov, self.fov, device=dev)

    # ------------------------------------------------------------------ worlds
    def _draw(self, count: int) -> torch.Tensor:
        """The pool indices of the next ``count`` episodes' worlds (:meth:`WorldPool.draw`); when a fresh
        pool replaces the old one, the running episodes keep their worlds (copied to its end)."""
        pool_ids, moved = self.pool.draw(count, self.world_id)
        if moved is not None:  # episodes in flight now point at their copies at the end of the pool
            self._use_encoding()
            self.world_id = moved
            self.route_base = self._route_offsets(self.world_id)
        return pool_ids

    def _route_offsets(self, pool_ids: torch.Tensor) -> torch.Tensor:
        """(n, K) offsets of the obstacles' routes of worlds ``pool_ids`` in the flat route array."""
        k = torch.arange(self.num_obstacles, device=self.device)
        return (pool_ids.unsqueeze(1) * self.num_obstacles + k) * self._route_stride

    def load_world(self, env_ids: torch.Tensor, pool_ids: torch.Tensor) -> None:
        """Start fresh episodes in envs ``env_ids`` on pool worlds ``pool_ids`` (both (n,) long)."""
        enc = self.pool.encoding
        self.world_id[env_ids] = pool_ids
        start = enc.start[pool_ids]
        self.pos[env_ids] = torch.stack(cell_to_rc(start, self.width), 1)
        self.goal[env_ids] = enc.goal[pool_ids]
        self.path_len[env_ids] = enc.path_len[pool_ids]
        self.progress[env_ids] = 0
        if self._replan:
            self.best_dist[env_ids] = enc.start_dist[pool_ids]
        self.steps[env_ids] = 0
        self.obstacles.index[env_ids] = 0
        self.obstacles.direction[env_ids] = 1
        self.obstacles.cell[env_ids] = enc.routes[pool_ids, :, 0].to(torch.int64)
        self.route_len[env_ids] = enc.route_len[pool_ids]
        self.route_base[env_ids] = self._route_offsets(pool_ids)

    # ------------------------------------------------------------------ observation
    def _cell_base(self, env_ids: torch.Tensor | None) -> torch.Tensor:
        """Offset (n,) of each env's world in the flat padded pool arrays."""
        wid = self.world_id if env_ids is None else self.world_id[env_ids]
        return wid * (self.hp * self.wp)

    def _padded(self, pos: torch.Tensor) -> torch.Tensor:
        """Flat index (n,) inside a padded grid of cells ``pos`` (n, 2) (row, col)."""
        return (pos[:, 0] + self.half) * self.wp + pos[:, 1] + self.half

    def _frame(self, env_ids: torch.Tensor | None = None, out: torch.Tensor | None = None) -> torch.Tensor:
        """Current frame (n, 2, S, S) of envs ``env_ids`` (all when None), written into ``out``."""
        pos = self.pos if env_ids is None else self.pos[env_ids]
        cell = self.obstacles.cell if env_ids is None else self.obstacles.cell[env_ids]
        progress = self.progress if env_ids is None else self.progress[env_ids]
        path_len = self.path_len if env_ids is None else self.path_len[env_ids]
        n, s, h = pos.shape[0], self.fov, self.half
        if out is None:
            out = torch.empty(n, 2, s, s, device=self.device)
        r, c = pos[:, 0], pos[:, 1]
        # window top-left in padded coordinates is the robot cell itself
        corner = (self._cell_base(env_ids) + r * self.wp + c).to(torch.int32)
        idx = (corner.unsqueeze(1) + self._win).view(-1)  # (n * S * S,) int32
        g = self._grid_flat.index_select(0, idx).view(n, s * s)  # BLOCKED, -1 off the path, or index
        view = out[:, 0]
        view.copy_((g == BLOCKED).view(n, s, s))  # 1 static / outside, 0 free
        if self.num_obstacles:
            orow = cell // self.width - r.unsqueeze(1) + h
            ocol = cell % self.width - c.unsqueeze(1) + h
            inside = (orow >= 0) & (orow < s) & (ocol >= 0) & (ocol < s) & (cell < self._parked)
            slot = torch.where(inside, orow * s + ocol, s * s)
            occ = torch.zeros(n, s * s + 1, dtype=torch.bool, device=self.device)
            occ.scatter_(1, slot, True)
            view.masked_fill_(occ[:, : s * s].view(n, s, s), self.moving_value)
        # code: 0 off the path, 1 reached, 2 ahead, 3 goal (the goal is always ahead until the end);
        # compared in the grid's own small dtype, which is much cheaper than promoting to int64
        if self._field:
            out[:, 1].copy_(self._field_channel(idx, n))
            return out
        if self._replan and self.settings.guidance.observe:
            code = self._descent_code(corner, r, c, self._cell_base(env_ids))
            code.masked_fill_(g == path_len.to(g.dtype).unsqueeze(1), 3)
        else:
            code = (g >= 0).to(torch.uint8)
            code += g > progress.to(g.dtype).unsqueeze(1)
            code += g == path_len.to(g.dtype).unsqueeze(1)
        out[:, 1].copy_(self._guide_lut.index_select(0, code.view(-1).to(torch.int64)).view(n, s, s))
        return out

    def _field_channel(self, idx: torch.Tensor, n: int) -> torch.Tensor:
        """(n, S, S) float32 guidance channel of ``guidance.field`` for the windows whose flat padded cells
        are ``idx`` (n * S * S,): how much closer to the goal each cell is than the robot (the window's
        centre), in units of ``2 (S - 1)`` moves, clipped to [-1, 1]; -1 where the distance is -1; with
        ``guidance.field_goal``, 2 on the goal."""
        s, h = self.fov, self.half
        d = self._dist_flat.index_select(0, idx).view(n, s, s).to(torch.float32)
        gain = (d[:, h : h + 1, h : h + 1] - d).div_(self._replan_moves).clamp_(-1.0, 1.0)
        if self._field_goal:
            gain.masked_fill_(d == 0, 2.0)
        return gain.masked_fill_(d < 0, -1.0)

    def _descent_code(
        self, corner: torch.Tensor, r: torch.Tensor, c: torch.Tensor, base: torch.Tensor
    ) -> torch.Tensor:
        """(n, S * S) uint8: 2 on the re-anchored path's cells in each window, 0 elsewhere.

        ``corner`` (n,) int32 is each window's top-left in the flat padded pool, ``r``, ``c`` (n,) the
        robots' rows and columns, ``base`` (n,) their worlds' offsets. The path is walked from the robot's
        cell for ``2 * (S - 1)`` moves, one gather per move for all envs at once (it stays on the goal).
        """
        n, s, wp = corner.shape[0], self.fov, self.wp
        walk = torch.empty(self._replan_moves + 1, n, dtype=torch.int32, device=self.device)  # (T+1, n)
        walk[0] = corner + self.half * (wp + 1)  # the robot's cell
        for t in range(self._replan_moves):
            torch.index_select(self._succ_flat, 0, walk[t], out=walk[t + 1])
        local = walk - base.to(torch.int32)  # index inside the robot's padded world grid (int32: cheaper)
        row = local // wp - r.to(torch.int32)  # window coordinates: the window's top-left is padded (r, c)
        col = local % wp - c.to(torch.int32)
        inside = (row >= 0) & (row < s) & (col >= 0) & (col < s)
        # cells outside the window land on the robot's own slot, which is on the path anyway
        slot = torch.where(inside, row * s + col, self.half * (s + 1)).t()  # (n, T + 1)
        return torch.zeros(n, s * s, dtype=torch.uint8, device=self.device).scatter_(1, slot, 2)

    def _output(
        self, reward=None, terminated=None, truncated=None, success=None, collision=None
    ) -> TensorDict:
        n = self.num_envs
        false = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        out = {
            "observation": self.frames.view(n, -1, self.fov, self.fov),
            "success": false if success is None else success,
            "collision": false if collision is None else collision,
            "terminated": false if terminated is None else terminated,
            "truncated": false if truncated is None else truncated,
        }
        out["done"] = out["terminated"] | out["truncated"]
        if self.settings.env.action_mask != "none":
            out["action_mask"] = self.action_mask()
        if reward is not None:
            out["reward"] = reward
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def action_mask(self, mode: str | None = None) -> torch.Tensor:
        """(N, 5) bool, True where an action is allowed now (see the class docstring).

        Args:
            mode: ``none`` (all allowed), ``static`` or ``shield``; None means ``env.action_mask``.
        """
        mode = self.settings.env.action_mask if mode is None else mode
        n, h = self.num_envs, self.half
        allowed = torch.ones(n, 5, dtype=torch.bool, device=self.device)
        if mode == "none":
            return allowed
        if mode not in ("static", "shield"):
            raise ValueError(f"action_mask: mode must be 'none', 'static' or 'shield', got {mode!r}")
        target = self.pos.unsqueeze(1) + self._moves[:IDLE]  # (N, 4, 2) cells of the four moves
        flat = (target[..., 0] + h) * self.wp + target[..., 1] + h  # (N, 4) in the padded grid
        cells = self._grid_flat.index_select(0, (self._cell_base(None).unsqueeze(1) + flat).view(-1))
        allowed[:, :IDLE] = cells.view(n, IDLE) != BLOCKED  # static obstacle or outside the map
        if mode == "shield" and self.num_obstacles:
            o_row = self.obstacles.cell // self.width  # (N, K)
            o_col = self.obstacles.cell % self.width
            r, c = self.pos[:, :1], self.pos[:, 1:]  # (N, 1)
            visible = ((o_row - r).abs() <= h) & ((o_col - c).abs() <= h)  # (N, K) in the S x S view
            visible &= self.obstacles.cell < self._parked  # inactive slots are on no map
            dist = (target[..., :1] - o_row.unsqueeze(1)).abs() + (target[..., 1:] - o_col.unsqueeze(1)).abs()
            threat = ((dist <= 1) & visible.unsqueeze(1)).any(-1)  # (N, 4): on or next to an obstacle
            allowed[:, :IDLE] &= ~threat
        return allowed

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs)
        if mask is None or bool(mask.all()):
            env_ids = torch.arange(self.num_envs, device=self.device)
            self.load_world(env_ids, self._draw(self.num_envs))
            self.frames = self._frame().unsqueeze(1).repeat(1, self.settings.fov.stack, 1, 1, 1)
        else:
            env_ids = mask.nonzero().squeeze(1)
            if env_ids.numel():
                self.load_world(env_ids, self._draw(int(env_ids.numel())))
                frames = self.frames.clone()  # earlier outputs keep their own copy
                frames[env_ids] = self._frame(env_ids).unsqueeze(1)
                self.frames = frames
        return self._output()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        s = self.settings
        n, w = self.num_envs, self.width
        action = tensordict.get("action").reshape(n)
        if action.dtype.is_floating_point or action.dtype == torch.bool:
            raise ValueError(f"action must be integer ids in [0, 5), got dtype {action.dtype}")
        old = self.pos
        new = old + self._moves[action]  # (N, 2)
        base = self._cell_base(None)
        hit_static = self._grid_flat.index_select(0, base + self._padded(new)) == BLOCKED  # or off the map
        old_cell = old[:, 0] * w + old[:, 1]
        new_cell = new[:, 0] * w + new[:, 1]  # meaningless where hit_static (off the map): masked below
        if self.num_obstacles:
            prev_cells = self.obstacles.cell
            u = torch.rand(prev_cells.shape, generator=self.rng, device=self.device)
            # Obstacles see the robot where it is now, not where it is going.
            self.obstacles, _, _ = step_obstacles(
                (self._routes_flat, self.route_base),
                self.route_len,
                self.obstacles,
                old_cell.unsqueeze(1),
                u,
                s.env.p_wait,
                self._parked + 1,  # the parked cell too: inactive slots claim it (and only they)
            )
            hit_moving = robot_collides(old_cell, new_cell, prev_cells, self.obstacles.cell) & ~hit_static
        else:
            hit_moving = torch.zeros_like(hit_static)
        collision = hit_static | hit_moving
        final = torch.where(collision.unsqueeze(1), old, new)
        at_goal = (final[:, 0] * w + final[:, 1] == self.goal) & ~collision

        # the robot is never on a blocked cell, so these are guidance indices (-1 off the path)
        prev_index = self._grid_flat.index_select(0, base + self._padded(old)).to(torch.int64)
        new_index = self._grid_flat.index_select(0, base + self._padded(final)).to(torch.int64)
        reward, self.progress = guidance_reward(
            prev_index, new_index, self.progress, collision, at_goal, s.reward, s.guidance.reward
        )
        if self._replan:  # Eq. 1 on the re-anchored guidance: new minimum distances to the goal pay r2
            new_dist = self._dist_flat.index_select(0, base + self._padded(final)).to(torch.int64)
            reward, self.best_dist = descent_reward(
                new_dist, self.best_dist, collision, at_goal, s.reward, s.guidance.reward
            )
        self.pos = final
        self.steps = self.steps + 1
        terminated = at_goal | (collision & s.env.collision_ends_episode)
        truncated = (self.steps >= self.max_steps) & ~terminated
        frames = torch.empty_like(self.frames)  # a new tensor: earlier outputs keep theirs
        frames[:, :-1] = self.frames[:, 1:]
        self._frame(out=frames[:, -1])
        self.frames = frames
        return self._output(
            reward=reward.unsqueeze(1),
            terminated=terminated.unsqueeze(1),
            truncated=truncated.unsqueeze(1),
            success=at_goal.unsqueeze(1),
            collision=collision.unsqueeze(1),
        )

    def _set_seed(self, seed: int | None) -> None:
        seed = int(seed) if seed is not None else 0
        self.rng.manual_seed(seed)
        self.pool.restart()  # a reseeded pool starts from scratch
        self._use_encoding()
        self._alloc_state()

    # ------------------------------------------------------------------ run state (checkpoints)
    #: the per-env tensors of the episodes in flight (the route offsets follow from ``world_id``)
    _RUN_TENSORS = (
        "world_id", "pos", "goal", "path_len", "progress", "best_dist", "steps", "route_len", "frames",
    )  # fmt: skip

    def run_state(self) -> dict:
        """Everything the next steps and resets depend on, as CPU tensors and plain containers (a
        checkpoint entry, loadable with ``torch.load(weights_only=True)``): every env's episode in
        flight (robot, goal, guidance progress, step counter, moving obstacles, frame stack), the
        generator's state and the world pool's (:meth:`WorldPool.run_state`). Copies: later steps never
        change them."""
        state = {name: getattr(self, name).cpu().clone() for name in self._RUN_TENSORS}
        obstacles = self.obstacles
        state["obstacles"] = {f.name: getattr(obstacles, f.name).cpu().clone() for f in fields(obstacles)}
        state["rng"] = self.rng.get_state()
        state["pool"] = self.pool.run_state()
        return state

    def load_run_state(self, state: dict) -> None:
        """Continue from :meth:`run_state` of an env with the same settings and ``num_envs``: its
        episodes go on exactly as they would have. Raises ``ValueError`` when that env differs."""
        stored, here = list(state["frames"].shape), list(self.frames.shape)
        if stored != here:
            raise ValueError(
                f"the stored env state has {stored[0]} envs with frame stacks {stored[1:]}, this env "
                f"{here[0]} with {here[1:]}"
            )
        self.pool.load_run_state(state["pool"])
        self._use_encoding()
        for name in self._RUN_TENSORS:
            setattr(self, name, state[name].to(self.device))
        self.obstacles = ObstacleState(**{k: v.to(self.device) for k, v in state["obstacles"].items()})
        self.route_base = self._route_offsets(self.world_id)
        self.rng.set_state(state["rng"])

    # ------------------------------------------------------------------ the state, read-only
    def state(self) -> EnvState:
        """A read-only snapshot of the state of all N envs (:class:`~hybridnav.env.state.EnvState`).

        Its tensors are copies (see the class docstring): callers may keep or modify them freely.
        """
        return EnvState(
            height=self.height,
            width=self.width,
            pos=self.pos.clone(),
            cell=self.robot_cell(),
            goal=self.goal.clone(),
            world_id=self.world_id.clone(),
            path_len=self.path_len.clone(),
            progress=self.progress.clone(),
            best_dist=self.best_dist.clone(),
            steps=self.steps.clone(),
            obstacle_cells=self.obstacles.cell.clone(),
            route_len=torch.where(self.obstacles.cell < self._parked, self.route_len, 0),
            _worlds=self.pool.worlds,
        )

    def robot_cell(self) -> torch.Tensor:
        """(N,) long flat cell of the robot (a new tensor)."""
        return rc_to_cell(self.pos[:, 0], self.pos[:, 1], self.width)

    def window_guidance_index(self) -> torch.Tensor:
        """(N, S, S) long index along the guidance P_g of every cell in each robot's field of view
        (window coordinates, the robot at the centre); -1 off the path, on static cells and outside the
        map. Cells with an index above ``state().progress`` are the ones shown as ahead. A new tensor."""
        n, s = self.num_envs, self.fov
        corner = (self._cell_base(None) + self.pos[:, 0] * self.wp + self.pos[:, 1]).to(torch.int32)
        g = self._grid_flat.index_select(0, (corner.unsqueeze(1) + self._win).view(-1)).view(n, s, s)
        return g.to(torch.int64).clamp_min_(-1)

    def window_goal_distance(self) -> torch.Tensor:
        """(N, S, S) long static distance to the goal (4-connected moves on the static map) of every cell
        in each robot's field of view (window coordinates); -1 on static cells, outside the map and on
        cells cut off from the goal. A new tensor (what the privileged ``goal_replan`` expert reads)."""
        n, s, h = self.num_envs, self.fov, self.half
        d = torch.arange(s, device=self.device) - h
        rows = self.pos[:, 0].view(n, 1, 1) + d.view(1, s, 1)
        cols = self.pos[:, 1].view(n, 1, 1) + d.view(1, 1, s)
        inside = (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)
        cell = (
            self.world_id.view(n, 1, 1) * (self.height * self.width)
            + rows.clamp(0, self.height - 1) * (self.width)
            + cols.clamp(0, self.width - 1)
        )
        dist = self.pool.worlds.goal_dist.reshape(-1)[cell.view(-1)].view(n, s, s).to(torch.int64)
        return torch.where(inside, dist, -1)

    def window_obstacle_reach(self) -> torch.Tensor:
        """(N, S, S) bool cells of each robot's field of view that a moving obstacle may stand on after
        the next step: its cell and the cells before and after it on its route (it moves on, waits or
        reverses). A new tensor (what the privileged ``goal_replan`` expert reads)."""
        n, s, h, k = self.num_envs, self.fov, self.half, self.num_obstacles
        out = torch.zeros(n, s * s + 1, dtype=torch.bool, device=self.device)
        if k:
            idx = self.obstacles.index.unsqueeze(-1) + torch.arange(-1, 2, device=self.device)  # (N, K, 3)
            idx = torch.minimum(idx.clamp_min(0), (self.route_len - 1).unsqueeze(-1))
            cells = self._routes_flat[(self.route_base.unsqueeze(-1) + idx).view(-1)].view(n, 3 * k)
            cells = cells.to(torch.int64)
            orow = cells // self.width - self.pos[:, :1] + h
            ocol = cells % self.width - self.pos[:, 1:] + h
            inside = (orow >= 0) & (orow < s) & (ocol >= 0) & (ocol < s) & (cells < self._parked)
            out.scatter_(1, torch.where(inside, orow * s + ocol, s * s), True)
        return out[:, : s * s].view(n, s, s)

    def guidance_path(self, env: int) -> np.ndarray:
        """(L + 1, 2) int array of the guidance of env ``env``'s current world, start to goal (the same
        as ``state().guidance_rc(env)``)."""
        wid = int(self.world_id[env])
        w = self.pool.worlds
        cells = w.path[wid, : int(w.path_len[wid]) + 1].cpu().numpy()
        return np.stack(cell_to_rc(cells, self.width), 1)


def make_env(
    cfg: Any = None, num_envs: int = 1, device: torch.device | str = "cpu", worlds: Worlds | None = None
) -> GridNavEnv:
    """Build the environment from the composed root config (``conf/config.yaml``).

    ``cfg`` may be a Hydra/OmegaConf config, a :class:`~hybridnav.config.WorldSettings`, or a list of
    Hydra overrides such as ``["env=dynamic", "map.height=32"]`` (``None``: the defaults), composed on
    the project's ``conf/`` by :func:`hybridnav.compose`. With ``worlds`` the env plays exactly those
    worlds, in a seeded order, instead of generating a pool (the ``map`` group is then ignored).
    """
    if cfg is None or isinstance(cfg, list | tuple):
        from hybridnav.compose import compose

        cfg = compose(cfg)
    settings = cfg if isinstance(cfg, WorldSettings) else world_settings(cfg)
    return GridNavEnv(settings, num_envs=num_envs, device=device, worlds=worlds)
