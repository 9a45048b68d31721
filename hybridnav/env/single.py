"""One world of :class:`~hybridnav.env.grid_env.GridNavEnv` stepped by a compiled kernel, on the CPU.

The batched env pays a few microseconds per torch op and per ``TensorDict``; for one world that is most
of a step (about 2 ms). :class:`SingleWorld` steps the world of a ``GridNavEnv`` with ``num_envs == 1``
through :func:`_step_world`, one numba call per step over numpy views of the env's own pool encoding
(:mod:`hybridnav.env.encoding`), drawing its randomness from the env's generator in the env's order.
The env keeps the settings, the world pool and the generator; this class keeps the episode's state.

It computes the same dynamics, Eq. 1 and observation as ``GridNavEnv._step`` / ``_frame`` /
``action_mask`` (the contract in the ``GridNavEnv`` docstring), in the same dtypes (float32 rewards
and frames), so a seed and an action sequence give the same observations, rewards, dones and masks
bit for bit; ``tests/test_gym.py`` compares the two step by step over every configuration switch.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

from hybridnav.env.encoding import BLOCKED
from hybridnav.env.grid_env import FREE, GOAL, MOVES, PATH_AHEAD, PATH_DONE, GridNavEnv

MASK_MODES = {"none": 0, "static": 1, "shield": 2}

# Slots of the int64 state vector ``st``.
ROW, COL, GOAL_CELL, PATH_LEN, PROGRESS, BEST, STEPS, BASE = range(8)
# Slots of the int64 settings vector ``ip`` (sizes, switches).
H, W, WP, HALF, MAX_STEPS, REPLAN_MOVES, PAY, REPLAN, DESCENT, ENDS, MASK = range(11)
# Slots of the float32 settings vector ``fp``: the guidance channel's values by code (0-3), Eq. 1's
# rewards, a moving obstacle's view value, p_wait (compared with float32 draws in float32, as torch does).
LUT, R1, R2, R3, R_COLL, R_TERM, MOVING, P_WAIT = 0, 4, 5, 6, 7, 8, 9, 10
_MOVES = np.array(MOVES, dtype=np.int64)  # (5, 2) (d_row, d_col) per action


class SingleWorld:
    """The episode state of the one world of ``env`` (a CPU :class:`GridNavEnv`, ``num_envs == 1``).

    :meth:`reset` starts the next world of the env's pool (``env``'s seeded draw, as ``env.reset()``);
    :meth:`step` advances it. Outputs are fresh numpy arrays: the observation (2 * N_t, S, S) float32
    and, when ``env.action_mask != none``, the mask (5,) bool of the state just returned.

    Raises:
        ValueError: ``env`` is not on the CPU or has more than one world.
    """

    def __init__(self, env: GridNavEnv) -> None:
        if env.device.type != "cpu":
            raise ValueError(f"SingleWorld steps a CPU env, got device {env.device}")
        if env.num_envs != 1:
            raise ValueError(f"SingleWorld steps one world, got num_envs={env.num_envs}")
        s = env.settings
        if s.guidance.field:
            raise ValueError(
                "config key 'guidance.field': the single-world env (Gymnasium, SB3) shows the path, not the "
                "distance field; use the batched GridNavEnv or guidance.field=false"
            )
        self.env = env
        self.k = env.num_obstacles
        self.stack, self.fov = s.fov.stack, env.fov
        self.frames = np.zeros((self.stack, 2, self.fov, self.fov), dtype=np.float32)
        self.st = np.zeros(8, dtype=np.int64)
        self.obst = np.zeros((3, self.k), dtype=np.int64)  # route index, direction, cell
        self.route_len = np.zeros(self.k, dtype=np.int64)
        self.route_base = np.zeros(self.k, dtype=np.int64)
        # per-cell claims, zero between steps; the last is the parked cell H * W of inactive obstacle slots
        self.count = np.zeros(env.height * env.width + 1, dtype=np.uint8)
        self.mask = np.ones(5, dtype=bool)
        self._uniform = torch.empty(self.k)  # the obstacles' draws of a step, in place
        self.u = self._uniform.numpy()  # a view of them
        lut = (FREE, PATH_DONE, PATH_AHEAD, GOAL) if s.guidance.observe else (FREE, FREE, FREE, GOAL)
        r = s.reward
        self.fp = np.array(
            [*lut, r.r1, r.r2, r.r3, r.r_collision, r.r_terminal, env.moving_value, s.env.p_wait],
            dtype=np.float32,
        )
        self.replan = bool(s.guidance.replan)
        self.mask_mode = MASK_MODES[s.env.action_mask]
        ip = [env.height, env.width, env.wp, env.half, env.max_steps, env._replan_moves]
        ip += [s.guidance.reward, self.replan, self.replan and s.guidance.observe]
        ip += [s.env.collision_ends_episode, self.mask_mode]
        self.ip = np.array(ip, dtype=np.int64)
        self.grid_size = env.hp * env.wp  # cells of one padded world grid
        self._enc = None
        self.started = False  # True once reset

    def _views(self) -> None:
        """Numpy views (no copies) of the env's current pool encoding."""
        enc = self.env.pool.encoding
        self._enc = enc
        self.grid = enc.grid.reshape(-1).numpy()
        self.routes = enc.routes.reshape(-1).numpy()
        self.route_stride = enc.routes.shape[2]
        if self.replan:
            self.dist = enc.dist.reshape(-1).numpy()
            self.succ = enc.step.reshape(-1).numpy()  # descent offsets: the successor is x + step[x]
        else:
            self.dist = self.succ = np.zeros(1, dtype=np.int32)
        self.start = enc.start.numpy()
        self.goal = enc.goal.numpy()
        self.path_len = enc.path_len.numpy()
        self.start_dist = enc.start_dist.numpy()
        self.all_route_len = enc.route_len.numpy()

    def reset(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Load the env pool's next world; returns the first observation and the mask (or None)."""
        ids, _ = self.env.pool.draw(1, None)  # the batched env's draw: the same generator calls and world
        if self.env.pool.encoding is not self._enc:  # a fresh pool (nothing in flight to keep)
            self._views()
        _load_world(
            int(ids[0]), self.start, self.goal, self.path_len, self.start_dist, self.all_route_len,
            self.routes, self.route_stride, self.grid_size, self.st, self.obst, self.route_len,
            self.route_base, self.grid, self.succ, self.frames, self.fp, self.ip, self.mask,
        )  # fmt: skip
        self.started = True
        return self._out()

    def _out(self) -> tuple[np.ndarray, np.ndarray | None]:
        obs = self.frames.reshape(2 * self.stack, self.fov, self.fov).copy()
        return obs, (self.mask.copy() if self.mask_mode else None)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, bool, bool, np.ndarray | None]:
        """One step with ``action`` (an int in [0, 5), checked by the caller).

        Returns:
            (observation, reward, terminated, truncated, success, collision, mask or None).
        """
        if not self.started:
            raise RuntimeError("SingleWorld.step called before reset()")
        env = self.env
        if self.k:  # the batched env's draw (torch.rand((1, K)): the same numbers), from its generator
            self._uniform.uniform_(generator=env.rng)
        reward, term, trunc, success, collision = _step_world(
            action, self.grid, self.routes, self.dist, self.succ, self.st, self.obst, self.route_len,
            self.route_base, self.u, self.count, self.frames, self.fp, self.ip, self.mask,
        )  # fmt: skip
        obs, mask = self._out()
        return obs, float(reward), term, trunc, success, collision, mask


@njit(cache=True, nogil=True)
def _frame(grid, succ, st, obst, out, fp, ip):
    """Write the current frame (2, S, S) into ``out``: ``GridNavEnv._frame`` for one world."""
    w, wp, half, t_moves = ip[W], ip[WP], ip[HALF], ip[REPLAN_MOVES]
    s = out.shape[1]
    r, c, base = st[ROW], st[COL], st[BASE]
    corner = base + r * wp + c  # the window's top-left in the flat padded pool is the robot's cell
    path_len, progress = st[PATH_LEN], st[PROGRESS]
    descent = ip[DESCENT] != 0
    if descent:  # code 2 on the re-anchored path's cells (GridNavEnv._descent_code)
        code = np.zeros(s * s, dtype=np.uint8)
        x = corner + half * (wp + 1)
        for _t in range(t_moves + 1):
            local = x - base
            row = local // wp - r
            col = local % wp - c
            if 0 <= row < s and 0 <= col < s:
                code[row * s + col] = 2
            else:
                code[half * (s + 1)] = 2
            x = x + succ[x]
    for i in range(s):
        for j in range(s):
            g = grid[corner + i * wp + j]
            out[0, i, j] = 1.0 if g == BLOCKED else 0.0
            if descent:
                k = code[i * s + j]
                if g == path_len:
                    k = 3
            else:
                k = (1 if g >= 0 else 0) + (1 if g > progress else 0) + (1 if g == path_len else 0)
            out[1, i, j] = fp[LUT + k]
    for k in range(obst.shape[1]):
        cell = obst[2, k]
        if cell >= ip[H] * w:  # an inactive slot, parked off the map
            continue
        orow = cell // w - r + half
        ocol = cell % w - c + half
        if 0 <= orow < s and 0 <= ocol < s:
            out[0, orow, ocol] = fp[MOVING]


@njit(cache=True, nogil=True)
def _action_mask(grid, st, obst, ip, mask):
    """``GridNavEnv.action_mask`` for one world, written into ``mask`` (5,) bool."""
    mask[:] = True
    mode = ip[MASK]
    if mode == 0:
        return
    moves = _MOVES
    w, wp, half = ip[W], ip[WP], ip[HALF]
    r, c, base = st[ROW], st[COL], st[BASE]
    for m in range(4):
        tr, tc = r + moves[m, 0], c + moves[m, 1]
        mask[m] = grid[base + (tr + half) * wp + tc + half] != BLOCKED
        if mode == 2:
            for k in range(obst.shape[1]):
                if obst[2, k] >= ip[H] * w:  # an inactive slot, parked off the map
                    continue
                orow, ocol = obst[2, k] // w, obst[2, k] % w
                if abs(orow - r) <= half and abs(ocol - c) <= half and abs(tr - orow) + abs(tc - ocol) <= 1:
                    mask[m] = False


@njit(cache=True, nogil=True)
def _load_world(
    pool_id, start, goal, path_len, start_dist, all_route_len, routes, route_stride, grid_size, st, obst,
    route_len, route_base, grid, succ, frames, fp, ip, mask,
):  # fmt: skip
    """``GridNavEnv.load_world`` and ``_reset`` for one world: the episode's state on pool world
    ``pool_id``, its first frames (all N_t equal) and its mask."""
    w = ip[W]
    st[ROW], st[COL] = start[pool_id] // w, start[pool_id] % w
    st[GOAL_CELL] = goal[pool_id]
    st[PATH_LEN] = path_len[pool_id]
    st[PROGRESS] = 0
    st[BEST] = start_dist[pool_id] if ip[REPLAN] else 0
    st[STEPS] = 0
    st[BASE] = pool_id * grid_size
    k_n = obst.shape[1]
    for k in range(k_n):
        route_len[k] = all_route_len[pool_id, k]
        route_base[k] = (pool_id * k_n + k) * route_stride
        obst[0, k] = 0
        obst[1, k] = 1
        obst[2, k] = routes[route_base[k]]
    _frame(grid, succ, st, obst, frames[0], fp, ip)
    for t in range(1, frames.shape[0]):
        frames[t] = frames[0]
    _action_mask(grid, st, obst, ip, mask)


@njit(cache=True, nogil=True)
def _step_world(
    action, grid, routes, dist, succ, st, obst, route_len, route_base, u, count, frames, fp, ip, mask,
):  # fmt: skip
    """``GridNavEnv._step`` for one world: obstacles (:func:`hybridnav.obstacles.step_obstacles`), the
    robot's move and collision (:func:`~hybridnav.obstacles.robot_collides`), Eq. 1
    (:mod:`hybridnav.env.reward`), the step limit, the frame stack and the mask; state updated in place.

    Returns (reward float32, terminated, truncated, success, collision).
    """
    w, wp, half, max_steps = ip[W], ip[WP], ip[HALF], ip[MAX_STEPS]
    pay, replan, ends = ip[PAY] != 0, ip[REPLAN] != 0, ip[ENDS] != 0
    r1, r2, r3, r_coll, r_term, p_wait = fp[R1], fp[R2], fp[R3], fp[R_COLL], fp[R_TERM], fp[P_WAIT]
    moves = _MOVES
    base = st[BASE]
    r, c = st[ROW], st[COL]
    nr, nc = r + moves[action, 0], c + moves[action, 1]
    hit_static = grid[base + (nr + half) * wp + nc + half] == BLOCKED  # or off the map
    old_cell = r * w + c
    new_cell = nr * w + nc
    k_n = obst.shape[1]
    hit_moving = False
    if k_n:
        # obstacles: turn at the route's ends, claim the next cell, move if it is free and unclaimed
        target = np.empty(k_n, dtype=np.int64)
        for k in range(k_n):
            step = obst[0, k] + obst[1, k]
            if step >= route_len[k]:
                obst[1, k] = -1
            elif step < 0:
                obst[1, k] = 1
            target[k] = routes[route_base[k] + obst[0, k] + obst[1, k]]
        prev_cells = obst[2].copy()
        count[old_cell] = 2  # obstacles see the robot where it is now
        for k in range(k_n):
            count[prev_cells[k]] = 2
        for k in range(k_n):
            count[target[k]] += 1
        for k in range(k_n):
            prev = prev_cells[k]
            if count[target[k]] != 1:  # blocked: wait, or reverse (staying put this step)
                if not u[k] < p_wait:
                    obst[1, k] = -obst[1, k]
            else:
                obst[0, k] += obst[1, k]
                obst[2, k] = target[k]
            if not hit_static and (obst[2, k] == new_cell or (prev == new_cell and obst[2, k] == old_cell)):
                hit_moving = True  # onto an obstacle's new cell, or a swap
        count[old_cell] = 0  # back to all zeros for the next step
        for k in range(k_n):
            count[target[k]] = 0
            count[prev_cells[k]] = 0
    collision = hit_static or hit_moving
    if collision:
        nr, nc = r, c
    at_goal = (nr * w + nc == st[GOAL_CELL]) and not collision

    # Eq. 1 (guidance_reward, then descent_reward with guidance.replan)
    prev_index = np.int64(grid[base + (r + half) * wp + c + half])
    new_index = np.int64(grid[base + (nr + half) * wp + nc + half])
    progress = st[PROGRESS]
    advance = new_index > progress and not collision
    reward = r1
    if pay and advance:
        if prev_index == progress and new_index == progress + 1:
            reward = r2
        else:
            reward = r1 + np.float32(new_index - progress) * r3
    if advance:
        st[PROGRESS] = new_index
    if replan:
        new_dist = np.int64(dist[base + (nr + half) * wp + nc + half])
        closer = new_dist < st[BEST] and not collision
        reward = r1
        if closer:
            st[BEST] = new_dist
            if pay:
                reward = r2
    if at_goal:
        reward = r_term
    if collision:
        reward = r_coll
    st[ROW], st[COL] = nr, nc
    st[STEPS] += 1
    terminated = at_goal or (collision and ends)
    truncated = st[STEPS] >= max_steps and not terminated
    for t in range(frames.shape[0] - 1):
        frames[t] = frames[t + 1]
    _frame(grid, succ, st, obst, frames[frames.shape[0] - 1], fp, ip)
    _action_mask(grid, st, obst, ip, mask)
    return reward, terminated, truncated, at_goal, collision
