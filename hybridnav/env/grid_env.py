"""The batched grid world of the paper as a native TorchRL environment."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from hybridnav.config import WorldSettings, env_settings
from hybridnav.env.reward import guidance_reward
from hybridnav.maps import load_movingai
from hybridnav.obstacles import ObstacleState, step_obstacles
from hybridnav.worlds import Worlds, generate_worlds

# Action ids and their (d_row, d_col).
UP, DOWN, LEFT, RIGHT, IDLE = range(5)
ACTION_NAMES = ("up", "down", "left", "right", "idle")
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))

# Observation values (documented contract).
FREE = 0.0
STATIC = 1.0  # static obstacle or outside the map
MOVING = -1.0  # moving obstacle
PATH_AHEAD = 1.0  # guidance cell not reached yet
PATH_DONE = 0.5  # guidance cell already reached (paid)
GOAL = 2.0  # the goal, shown with or without guidance


class GridNavEnv(EnvBase):
    """N grid worlds with static and moving obstacles, stepped together (``batch_size == [N]``).

    **Worlds.** Each episode runs on a world: a static H x W map (random with ``map.static_density``,
    or a MovingAI file), a robot start and goal in one connected component, the global guidance P_g
    (a shortest 4-connected path on the static map, what A* returns), and
    ``round(env.dynamic_density * H * W)`` moving obstacles with their own start, goal and shortest
    route. Worlds are generated in bulk into a pool of ``map.pool_size``; a reset copies the next
    world of the pool. Each world serves ``map.pool_reuse`` episodes, then a fresh pool is generated.

    **Action** ``"action"``: ``Categorical(5)``, shape (N,): 0 Up, 1 Down, 2 Left, 3 Right, 4 Idle.

    **Observation** ``"observation"``: float32 (N, 2 * N_t, S, S), S = ``fov.size``, N_t =
    ``fov.stack``; the last N_t frames, oldest first, each two channels centred on the robot:

    * channel 2t, the field of view: 0 free, 1 static obstacle or outside the map, -1 moving obstacle;
    * channel 2t + 1, the guidance P_l: 1 a guidance cell not reached yet, 0.5 one already reached,
      2 the goal, 0 elsewhere. With ``guidance.observe = false`` only the goal (2) is shown.

    After a reset all N_t frames equal the first one. Also in every output: ``"success"`` and
    ``"collision"``, bool (N, 1), what ended (or happened in) the last step.

    **Reward** ``"reward"`` (N, 1), Eq. 1 as read in :mod:`hybridnav.env.reward`: r_collision,
    r_terminal, r2 for a step onto the next guidance cell, r1 + N_e * r3 for rejoining the path
    N_e cells further on, r1 otherwise (off the path, on a paid cell, idle).

    **Dynamics.** The robot moves first and claims its new cell; then the obstacles move
    (:mod:`hybridnav.obstacles`), treating that cell as taken. A collision is a move into a static
    obstacle or off the map, ending on a cell an obstacle occupies after the step, or swapping cells
    with an obstacle. With ``env.collision_ends_episode`` (default) it terminates the episode; else
    the robot stays where it was, is paid r_collision and carries on (obstacles then also keep out of
    the cell it left, so it can always fall back to it).

    **Termination.** ``terminated`` on the goal or a collision (when collisions end episodes);
    ``truncated`` once ``env.max_steps`` steps have passed (default H * W, more than any simple path,
    so an A* follower always finishes). ``done = terminated | truncated``.

    **Seeding.** All randomness comes from one ``torch.Generator`` owned by the env; ``set_seed(s)``
    reseeds it and regenerates the pool, so the same seed and actions give the same rollout.
    """

    batch_locked = True

    def __init__(self, settings: WorldSettings, num_envs: int = 1, device: torch.device | str = "cpu"):
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        device = torch.device(device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device {device} requested but CUDA is not available")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.settings = settings
        s = settings
        self.num_envs = num_envs
        if s.map.kind == "movingai":
            self.fixed_map = load_movingai(s.map.path)
            self.height, self.width = self.fixed_map.shape
        else:
            self.fixed_map = None
            self.height, self.width = s.map.height, s.map.width
        h, w = self.height, self.width
        self.num_obstacles = int(round(s.env.dynamic_density * h * w))
        self.max_steps = s.env.max_steps if s.env.max_steps is not None else h * w
        self.fov = s.fov.size
        self.half = self.fov // 2
        self.hp, self.wp = h + 2 * self.half, w + 2 * self.half
        free_cells = (
            int((~self.fixed_map).sum())
            if self.fixed_map is not None
            else h * w - int(round(s.map.static_density * h * w))
        )
        need = 2 + 2 * self.num_obstacles
        if free_cells < need:
            where = f"map file {s.map.path}" if self.fixed_map is not None else f"map {h}x{w}"
            raise ValueError(
                f"{where} has {free_cells} free cells, fewer than the {need} needed for start, goal and "
                f"{self.num_obstacles} moving obstacles (env.dynamic_density={s.env.dynamic_density})"
            )

        # Window offsets into the padded grid, (S*S,) long.
        dr = torch.arange(self.fov, device=device)
        self._win = (dr.view(-1, 1) * self.wp + dr.view(1, -1)).reshape(-1)
        self._moves = torch.tensor(MOVES, dtype=torch.int64, device=device)
        self._make_specs()
        self.rng = torch.Generator(device=device)
        self._seed_value = s.seed
        self.rng.manual_seed(s.seed)
        self._new_pool()
        self._alloc_state()

    # ------------------------------------------------------------------ set-up
    def _make_specs(self) -> None:
        n, s, t = self.num_envs, self.fov, self.settings.fov.stack
        self.observation_spec = Composite(
            observation=Bounded(
                low=-1.0, high=2.0, shape=(n, 2 * t, s, s), dtype=torch.float32, device=self.device
            ),
            success=Binary(n=1, shape=(n, 1), dtype=torch.bool, device=self.device),
            collision=Binary(n=1, shape=(n, 1), dtype=torch.bool, device=self.device),
            shape=(n,),
            device=self.device,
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

    def _new_pool(self) -> None:
        s = self.settings
        self.worlds: Worlds = generate_worlds(
            s.map.pool_size,
            self.num_obstacles,
            self.rng,
            height=self.height,
            width=self.width,
            density=s.map.static_density if self.fixed_map is None else 0.0,
            fixed_map=self.fixed_map,
            device=self.device,
        )
        w = self.worlds
        h, hw = self.half, self.height * self.width
        p = w.size
        static = torch.ones(p, self.hp, self.wp, dtype=torch.uint8, device=self.device)
        static[:, h : h + self.height, h : h + self.width] = w.blocked.to(torch.uint8)
        self._pool_static = static.view(p, -1)
        pidx = torch.full((p, self.hp, self.wp), -1, dtype=torch.int32, device=self.device)
        pidx[:, h : h + self.height, h : h + self.width] = (
            w.path_index().view(p, self.height, self.width).to(torch.int32)
        )
        self._pool_path = pidx.view(p, -1)
        del hw
        reuse = s.map.pool_reuse
        order = torch.cat([torch.randperm(p, generator=self.rng, device=self.device) for _ in range(reuse)])
        self._queue = order
        self._queue_pos = 0
        self.pool_generation = getattr(self, "pool_generation", -1) + 1

    def _alloc_state(self) -> None:
        n, dev = self.num_envs, self.device
        k, r = self.num_obstacles, max(self.worlds.routes.shape[2], 2)
        self.world_id = torch.zeros(n, dtype=torch.int64, device=dev)
        self.static = torch.ones(n, self.hp * self.wp, dtype=torch.uint8, device=dev)
        self.path_grid = torch.full((n, self.hp * self.wp), -1, dtype=torch.int32, device=dev)
        self.pos = torch.zeros(n, 2, dtype=torch.int64, device=dev)  # (row, col)
        self.goal = torch.zeros(n, dtype=torch.int64, device=dev)  # flat cell
        self.path_len = torch.ones(n, dtype=torch.int64, device=dev)
        self.progress = torch.zeros(n, dtype=torch.int64, device=dev)
        self.steps = torch.zeros(n, dtype=torch.int64, device=dev)
        self.routes = torch.zeros(n, k, r, dtype=torch.int64, device=dev)
        self.route_len = torch.full((n, k), 2, dtype=torch.int64, device=dev)
        self.obstacles = ObstacleState(
            index=torch.zeros(n, k, dtype=torch.int64, device=dev),
            direction=torch.ones(n, k, dtype=torch.int64, device=dev),
            cell=torch.zeros(n, k, dtype=torch.int64, device=dev),
        )
        self.frames = torch.zeros(n, self.settings.fov.stack, 2, self.fov, self.fov, device=dev)

    # ------------------------------------------------------------------ worlds
    def _draw(self, count: int) -> torch.Tensor:
        """Next ``count`` pool indices; regenerates the pool when its queue runs out."""
        taken = []
        while count > 0:
            if self._queue_pos >= self._queue.numel():
                self._new_pool()
            chunk = self._queue[self._queue_pos : self._queue_pos + count]
            self._queue_pos += chunk.numel()
            count -= chunk.numel()
            taken.append(chunk)
        return torch.cat(taken)

    def load_world(self, env_ids: torch.Tensor, pool_ids: torch.Tensor) -> None:
        """Start fresh episodes in envs ``env_ids`` on pool worlds ``pool_ids`` (both (n,) long)."""
        w = self.worlds
        self.world_id[env_ids] = pool_ids
        self.static[env_ids] = self._pool_static[pool_ids]
        self.path_grid[env_ids] = self._pool_path[pool_ids]
        start = w.start[pool_ids]
        self.pos[env_ids] = torch.stack([start // self.width, start % self.width], 1)
        self.goal[env_ids] = w.goal[pool_ids]
        self.path_len[env_ids] = w.path_len[pool_ids]
        self.progress[env_ids] = 0
        self.steps[env_ids] = 0
        routes = w.routes[pool_ids]
        if routes.shape[2] > self.routes.shape[2]:  # a new pool with longer routes: grow the buffer
            pad = routes.shape[2] - self.routes.shape[2]
            self.routes = torch.cat([self.routes, self.routes[..., -1:].expand(-1, -1, pad)], 2)
        elif routes.shape[2] < self.routes.shape[2]:
            pad = self.routes.shape[2] - routes.shape[2]
            routes = torch.cat([routes, routes[..., -1:].expand(-1, -1, pad)], 2)
        self.routes[env_ids] = routes
        self.route_len[env_ids] = w.route_len[pool_ids]
        self.obstacles.index[env_ids] = 0
        self.obstacles.direction[env_ids] = 1
        self.obstacles.cell[env_ids] = routes[:, :, 0]

    # ------------------------------------------------------------------ observation
    def _frame(self) -> torch.Tensor:
        """Current frame (N, 2, S, S) for every env."""
        n, s, h = self.num_envs, self.fov, self.half
        r, c = self.pos[:, 0], self.pos[:, 1]
        idx = (r * self.wp + c).unsqueeze(1) + self._win  # top-left of window in padded coords
        view = self.static.gather(1, idx).to(torch.float32) * STATIC  # (N, S*S)
        if self.num_obstacles:
            cell = self.obstacles.cell
            orow = cell // self.width - r.unsqueeze(1) + h
            ocol = cell % self.width - c.unsqueeze(1) + h
            inside = (orow >= 0) & (orow < s) & (ocol >= 0) & (ocol < s)
            slot = torch.where(inside, orow * s + ocol, torch.full_like(orow, s * s))
            occ = torch.zeros(n, s * s + 1, dtype=torch.float32, device=self.device)
            occ.scatter_(1, slot, 1.0)
            view = torch.where(occ[:, : s * s] > 0, torch.full_like(view, MOVING), view)
        g = self.path_grid.gather(1, idx).to(torch.int64)
        goal = g == self.path_len.unsqueeze(1)
        if self.settings.guidance.observe:
            prog = self.progress.unsqueeze(1)
            guide = torch.where(g > prog, PATH_AHEAD, torch.where(g >= 0, PATH_DONE, FREE))
            guide = torch.where(goal, GOAL, guide).to(torch.float32)
        else:
            guide = goal.to(torch.float32) * GOAL
        return torch.stack([view, guide], 1).view(n, 2, s, s)

    def _output(
        self, reward=None, terminated=None, truncated=None, success=None, collision=None
    ) -> TensorDict:
        n = self.num_envs
        false = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        out = {
            "observation": self.frames.reshape(n, -1, self.fov, self.fov),
            "success": false if success is None else success,
            "collision": false if collision is None else collision,
            "terminated": false if terminated is None else terminated,
            "truncated": false if truncated is None else truncated,
        }
        out["done"] = out["terminated"] | out["truncated"]
        if reward is not None:
            out["reward"] = reward
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs)
        if mask is None:
            env_ids = torch.arange(self.num_envs, device=self.device)
        else:
            env_ids = mask.nonzero().squeeze(1)
        if env_ids.numel():
            self.load_world(env_ids, self._draw(int(env_ids.numel())))
            frame = self._frame()
            stacked = frame.unsqueeze(1).expand_as(self.frames)
            if mask is None:
                self.frames = stacked.clone()
            else:
                self.frames = torch.where(mask.view(-1, 1, 1, 1, 1), stacked, self.frames)
        return self._output()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        s = self.settings
        n, w = self.num_envs, self.width
        action = tensordict.get("action").reshape(n)
        if action.dtype.is_floating_point:  # one-hot from some policies
            raise ValueError(f"action must be integer ids in [0, 5), got dtype {action.dtype}")
        old = self.pos
        new = old + self._moves[action]  # (N, 2)
        pad_idx = (new[:, 0] + self.half) * self.wp + new[:, 1] + self.half
        hit_static = self.static.gather(1, pad_idx.unsqueeze(1)).squeeze(1).bool()
        # Where the robot will be if nothing moving is in the way; obstacles keep out of it.
        claim = torch.where(hit_static.unsqueeze(1), old, new)
        old_cell = old[:, 0] * w + old[:, 1]
        claim_cell = claim[:, 0] * w + claim[:, 1]
        if self.num_obstacles:
            prev_cells = self.obstacles.cell
            claims = claim_cell.unsqueeze(1)
            if not s.env.collision_ends_episode:
                claims = torch.stack([claim_cell, old_cell], 1)
            u = torch.rand(self.obstacles.cell.shape, generator=self.rng, device=self.device)
            self.obstacles, _, _ = step_obstacles(
                self.routes, self.route_len, self.obstacles, claims, u, s.env.p_wait
            )
            ob = self.obstacles.cell
            onto = (ob == claim_cell.unsqueeze(1)).any(1)
            swap = ((prev_cells == claim_cell.unsqueeze(1)) & (ob == old_cell.unsqueeze(1))).any(1)
            hit_moving = onto | swap
        else:
            hit_moving = torch.zeros_like(hit_static)
        collision = hit_static | hit_moving
        final = torch.where(collision.unsqueeze(1), old, new)
        final_cell = final[:, 0] * w + final[:, 1]
        at_goal = (final_cell == self.goal) & ~collision

        prev_index = (
            self.path_grid.gather(1, ((old[:, 0] + self.half) * self.wp + old[:, 1] + self.half).unsqueeze(1))
            .squeeze(1)
            .to(torch.int64)
        )
        new_index = (
            self.path_grid.gather(
                1, ((final[:, 0] + self.half) * self.wp + final[:, 1] + self.half).unsqueeze(1)
            )
            .squeeze(1)
            .to(torch.int64)
        )
        reward, self.progress = guidance_reward(
            prev_index, new_index, self.progress, collision, at_goal, s.reward, s.guidance.reward
        )
        self.pos = final
        self.steps = self.steps + 1
        terminated = at_goal | (collision & s.env.collision_ends_episode)
        truncated = (self.steps >= self.max_steps) & ~terminated
        frame = self._frame()
        self.frames = torch.cat([self.frames[:, 1:], frame.unsqueeze(1)], 1)
        return self._output(
            reward=reward.unsqueeze(1),
            terminated=terminated.unsqueeze(1),
            truncated=truncated.unsqueeze(1),
            success=at_goal.unsqueeze(1),
            collision=collision.unsqueeze(1),
        )

    def _set_seed(self, seed: int | None) -> None:
        seed = int(seed) if seed is not None else 0
        self._seed_value = seed
        self.rng.manual_seed(seed)
        self._new_pool()

    # ------------------------------------------------------------------ helpers for users
    def robot_cell(self) -> torch.Tensor:
        """(N,) long flat cell of the robot."""
        return self.pos[:, 0] * self.width + self.pos[:, 1]

    def guidance_path(self, env: int) -> np.ndarray:
        """(L + 1, 2) int array of the guidance of env ``env``'s current world, start to goal."""
        wid = int(self.world_id[env])
        cells = self.worlds.path[wid, : int(self.worlds.path_len[wid]) + 1].cpu().numpy()
        return np.stack([cells // self.width, cells % self.width], 1)


def make_env(cfg: Any, num_envs: int = 1, device: torch.device | str = "cpu") -> GridNavEnv:
    """Build the environment from the composed root config (``conf/config.yaml``).

    ``cfg`` may be a Hydra/OmegaConf config or a :class:`~hybridnav.config.WorldSettings`.
    """
    settings = cfg if isinstance(cfg, WorldSettings) else env_settings(cfg)
    return GridNavEnv(settings, num_envs=num_envs, device=device)
