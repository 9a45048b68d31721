"""What drives the robot during evaluation: classical planners, a random walk and learned policies.

Every policy sees the batched env (:class:`~hybridnav.env.GridNavEnv`) and its latest output
tensordict and returns one action id per env, (N,) int64 (0 up, 1 down, 2 left, 3 right, 4 idle).
Classical policies read the env's state through its read-only view :meth:`~hybridnav.env.GridNavEnv.state`
(robot cell, goal, the world's map and guidance, the moving obstacles' cells); learned ones read only
``"observation"`` (and ``"action_mask"``), as in training.

* :class:`AStarFollower` (``policy=astar``) walks the static A* guidance P_g and ignores moving obstacles.
* :class:`AStarReplan` (``policy=astar_replan``), the classical peer of the learned planner: every
  step it replans A* from the robot to the goal with the moving obstacles inside the field of view
  treated as blocked, and idles when no path exists.
* :class:`RandomPolicy` (``policy=random``) draws uniform actions from its own seeded generator.
* :class:`LearnedPolicy` (``policy=ppo`` / ``policy=dqn``) runs a checkpoint's actor, greedy or
  sampled (``eval.actions``).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import GRUModule, LSTMModule

from hybridnav.config import ALGORITHMS
from hybridnav.env.grid_env import IDLE, MOVES, GridNavEnv
from hybridnav.experts import expert_actions
from hybridnav.maps.cells import cell_to_rc
from hybridnav.planning.astar import astar

CLASSICAL = ("astar", "astar_replan", "reactive", "fov_replan", "goal_replan", "field_replan", "random")
#: the learned policies: one per learner family of :data:`~hybridnav.config.ALGORITHMS` (``ppo``
#: runs ``ppo`` and ``ppo_paper`` checkpoints, ``dqn`` runs ``dqn`` ones)
LEARNED = tuple(dict.fromkeys(spec.family for spec in ALGORITHMS.values()))
POLICIES = CLASSICAL + LEARNED

# (d_row + 1, d_col + 1) -> action id; moves that are not single steps map to -1.
_ACTION_OF = torch.full((3, 3), -1, dtype=torch.int64)
for _a, (_dr, _dc) in enumerate(MOVES):
    _ACTION_OF[_dr + 1, _dc + 1] = _a


def step_action(src: torch.Tensor, dst: torch.Tensor, width: int) -> torch.Tensor:
    """Action ids (n,) moving from flat cells ``src`` (n,) to neighbouring flat cells ``dst`` (n,)."""
    src_r, src_c = cell_to_rc(src, width)
    dst_r, dst_c = cell_to_rc(dst, width)
    dr, dc = dst_r - src_r, dst_c - src_c
    if bool(((dr.abs() + dc.abs()) > 1).any()):
        raise ValueError("step_action: destination is not a 4-neighbour of the source")
    return _ACTION_OF.to(src.device)[dr + 1, dc + 1]


class Policy:
    """Base class: ``reset`` at the start of episodes, ``act`` every step."""

    name = "policy"
    batched = True  #: one call decides for all N envs at the same cost (else only for active ones)

    def reset(self, env: GridNavEnv, env_ids: torch.Tensor) -> None:
        """Envs ``env_ids`` (n,) long just started a new episode."""

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        """Actions (N,) int64 for every env; only envs with ``active`` (N,) bool need a real decision."""
        raise NotImplementedError

    def episode_escape_steps(self) -> torch.Tensor | None:
        """(N,) steps the frozen-obstacle escape drove in each env's current episode (what
        ``EpisodeRecord.escape_steps`` records); None for a policy without the escape."""
        return None

    def escape_driving(self) -> torch.Tensor | None:
        """(N,) bool the envs whose last action came from the escape (what
        ``EpisodeRecord.escape_collision`` is judged by); None for a policy without the escape."""
        return None


class AStarFollower(Policy):
    """Follow the static A* guidance of the current world, blind to moving obstacles.

    The robot stands on guidance cell ``state().progress`` (it never leaves the path: a collision
    either ends the episode or leaves it where it was) and steps to cell ``progress + 1``; on the goal
    it idles.
    """

    name = "astar"

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        st = env.state()
        path = st.guidance  # (N, L) flat cells
        last = st.path_len  # (N,)
        here = st.cell
        prog = st.progress
        on_path = path.gather(1, prog.unsqueeze(1)).squeeze(1) == here
        if not bool(on_path[active].all()):
            raise RuntimeError("astar follower: the robot left its guidance path (env contract changed?)")
        nxt = path.gather(1, torch.minimum(prog + 1, last).unsqueeze(1)).squeeze(1)
        action = step_action(here, nxt, env.width)
        return torch.where(active, action, torch.full_like(action, IDLE))


class AStarReplan(Policy):
    """Replan A* every step with the moving obstacles inside the field of view as static obstacles.

    Obstacles move at the same time as the robot and may step into any free neighbour of their cell,
    so for the first move the planner also treats the cells next to a visible obstacle as blocked.
    Obstacles never enter the robot's own cell, so waiting is always safe: the planner never collides
    with an obstacle it can see. Obstacles outside the S x S field of view are unknown to the robot,
    as for the learned policy. When the goal is cut off the robot idles and replans next step.
    """

    name = "astar_replan"
    batched = False  # one A* search per live env

    def __init__(self) -> None:
        self._maps: dict[int, np.ndarray] = {}

    def reset(self, env: GridNavEnv, env_ids: torch.Tensor) -> None:
        blocked = env.state().blocked[env_ids].cpu().numpy()
        for j, i in enumerate(env_ids.tolist()):
            self._maps[i] = blocked[j]

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        n, width, half = env.num_envs, env.width, env.half
        st = env.state()
        pos = st.pos.cpu().numpy()  # (N, 2)
        goal = st.goal.cpu().numpy()  # (N,)
        cells = st.obstacle_cells.cpu().numpy()  # (N, K)
        o_r, o_c = cell_to_rc(cells, width)
        visible = (np.abs(o_r - pos[:, :1]) <= half) & (np.abs(o_c - pos[:, 1:]) <= half)  # (N, K)
        visible &= st.obstacle_active.cpu().numpy()  # inactive slots are parked off the map
        actions = np.full(n, IDLE, dtype=np.int64)
        for i in np.flatnonzero(active.cpu().numpy()):
            grid = self._maps[i].copy()
            grid[o_r[i, visible[i]], o_c[i, visible[i]]] = True
            g = cell_to_rc(int(goal[i]), width)
            start = (int(pos[i, 0]), int(pos[i, 1]))
            grid[start] = False  # obstacles never share the robot's cell; keep A*'s input valid
            orc = np.stack([o_r[i, visible[i]], o_c[i, visible[i]]], 1)
            for dr, dc in MOVES[:4]:  # first moves into a cell a visible obstacle could enter: unsafe
                r, c = start[0] + dr, start[1] + dc
                if 0 <= r < grid.shape[0] and 0 <= c < grid.shape[1] and len(orc):
                    if (np.abs(orc - (r, c)).sum(1) <= 1).any():
                        grid[r, c] = True
            if grid[g] or start == g:
                continue
            route = astar(grid, start, g)
            if route is None:
                continue
            dr, dc = route[1][0] - start[0], route[1][1] - start[1]
            actions[i] = MOVES.index((dr, dc))
        return torch.as_tensor(actions, device=env.device)


class ReactivePolicy(Policy):
    """The reactive rule of :func:`hybridnav.experts.reactive_actions`, batched: it reads only the latest
    frame of the observation (step onto the adjacent guidance cell ahead unless a moving obstacle is on
    it or next to it, else idle). Never collides with a visible obstacle; can wait forever."""

    name = "reactive"

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        return expert_actions(self.name, env, td)


class FovReplanPolicy(Policy):
    """The batched local replanner of :func:`hybridnav.experts.fov_replan_actions`: plans inside the field
    of view around the visible moving obstacles towards the furthest visible guidance cell, and steps
    only onto cells no visible obstacle can enter this step. One tensor program for all N envs."""

    name = "fov_replan"

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        return expert_actions(self.name, env, td)


class GoalReplanPolicy(Policy):
    """The privileged local replanner of :func:`hybridnav.experts.goal_replan_actions`: plans inside the
    field of view around the visible moving obstacles towards the window cell closest to the goal on the
    static map (it reads the static goal distance of the window cells, which the observation does not
    show), stepping only onto cells no visible obstacle can enter this step."""

    name = "goal_replan"

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        return expert_actions(self.name, env, td)


class FieldReplanPolicy(Policy):
    """:class:`GoalReplanPolicy`'s search towards the window cell closest to the goal, stepping only onto
    cells free of and not next to a visible moving obstacle: it reads the window's static goal distances
    (what the observation shows with ``guidance.field``) and not the obstacles' routes."""

    name = "field_replan"

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        return expert_actions(self.name, env, td)


class RandomPolicy(Policy):
    """Uniform random actions from a generator seeded once (reproducible for a seed and batch size)."""

    name = "random"

    def __init__(self, seed: int, device: torch.device | str = "cpu") -> None:
        self.generator = torch.Generator(device=device)
        self.generator.manual_seed(seed)

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        return torch.randint(0, len(MOVES), (env.num_envs,), generator=self.generator, device=env.device)


def recurrent_state_keys(module: torch.nn.Module) -> tuple[str, ...]:
    """The recurrent state keys a module reads (those of its TorchRL ``GRUModule`` / ``LSTMModule``
    submodules, e.g. ``("recurrent_state",)``); empty for a feed-forward module."""
    keys: list[str] = []
    for m in module.modules():
        if isinstance(m, (GRUModule, LSTMModule)):
            keys += [k for k in m.in_keys[1:] if k != "is_init"]
    return tuple(keys)


class LearnedPolicy(Policy):
    """A trained actor (TensorDictModule reading ``"observation"``, writing ``"action"``).

    ``exploration`` is the TorchRL exploration type it runs under: ``DETERMINISTIC`` (default) for the
    greedy argmax, ``RANDOM`` to sample from a stochastic actor's distribution (``eval.actions=sample``;
    the draws come from torch's global RNG, which :func:`~hybridnav.evaluation.evaluate` seeds).

    A recurrent actor (``model=gru``: it holds a ``GRUModule`` / ``LSTMModule``) gets its state carried
    here, as the training collector carries it: every step passes each env's state and ``"is_init"``
    (True on its episode's first step, where the module starts from zero) and keeps the state the
    module returns under ``("next", <state key>)``; :meth:`reset` marks the envs that start an episode.
    """

    def __init__(
        self, module: torch.nn.Module, name: str, exploration: ExplorationType = ExplorationType.DETERMINISTIC
    ) -> None:
        self.module = module
        self.name = name
        self.exploration = exploration
        self.state_keys = recurrent_state_keys(module)
        self.state: dict[str, torch.Tensor] = {}  # state key -> (N, layers, memory), after the last step
        self.is_init: torch.Tensor | None = None  # (N, 1) bool: the env's next step starts an episode

    def reset(self, env: GridNavEnv, env_ids: torch.Tensor) -> None:
        if not self.state_keys:
            return
        if self.is_init is None or self.is_init.shape[0] != env.num_envs:
            self.is_init = torch.ones(env.num_envs, 1, dtype=torch.bool, device=env.device)
            self.state = {}
        self.is_init[env_ids] = True
        for value in self.state.values():
            value[env_ids] = 0.0

    def act(self, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor) -> torch.Tensor:
        inputs = td.select("observation", "action_mask", strict=False).clone()
        if self.state_keys:
            if self.is_init is None:
                self.reset(env, torch.arange(env.num_envs, device=env.device))
            inputs.set("is_init", self.is_init.clone())
            inputs.update(self.state)  # none before the first step: the module starts from zero
        with torch.no_grad(), set_exploration_type(self.exploration):
            out = self.module(inputs)
        if self.state_keys:
            self.state = {k: out.get(("next", k)) for k in self.state_keys}
            self.is_init.zero_()
        action = out.get("action")
        if action.shape == (env.num_envs, len(MOVES)):  # one-hot actions
            action = action.argmax(-1)
        if action.shape != (env.num_envs,):
            raise RuntimeError(
                f"policy '{self.name}' wrote an action of shape {tuple(action.shape)}, "
                f"expected ({env.num_envs},) ids or ({env.num_envs}, {len(MOVES)}) one-hot"
            )
        return action.to(torch.int64)
