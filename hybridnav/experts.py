"""Batched local experts: hand-written rules that act for all N envs at once with tensor ops.

They serve twice: as classical policies in the comparison table (``policy=reactive``,
``policy=fov_replan``) and as teachers for imitation (``train.imitation=reactive`` / ``fov_replan``),
where they label millions of states in minutes. Both read only what is inside the robot's S x S field
of view, in window coordinates centred on the robot (row/col ``S // 2``). Torch only, no TorchRL.

* :func:`reactive_actions` reads nothing but the latest frame of the paper's observation: step onto
  the adjacent guidance cell ahead unless a moving obstacle stands on it or next to it, else idle.
* :func:`fov_replan_actions` is a batched local replanner: it heads for the visible guidance cell
  furthest along the path (or the goal), by a breadth-first search inside the window that avoids the
  visible moving obstacles and the cells next to them (falling back to avoiding only their cells),
  and it only ever steps onto a *safe* cell (free, no obstacle on it or next to it); when no safe
  step gets it closer it idles. It needs the guidance index of every window cell, which the
  observation shows only as ahead / reached (the env supplies it, with the progress of its state view).
* :func:`goal_replan_actions` is the privileged teacher: the same in-window search and safe first step,
  but towards the window cell with the lowest *static goal distance* (the whole static map's BFS
  distance to the goal, which the world already stores), not along the fixed guidance. It is never lost
  away from the path, and a corridor that a visible obstacle blocks is planned around through any
  other opening in view. It reads the goal distance of the window cells, which the robot's own
  observation does not show.
* ``field_replan`` is the same search with :func:`safe_cells`' rule for the first step (every cell next
  to a visible obstacle is avoided, as ``fov_replan`` does): it reads nothing the robot's observation
  does not show with ``guidance.field`` (the window's goal distances, up to their clipping).

Safety: obstacles move at most one cell per step and never enter the robot's cell, so a step onto a
safe cell, or idling, can never collide with an obstacle the robot sees (and an obstacle it does not
see is more than one cell away from every neighbour of the robot when ``S >= 5``).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from hybridnav.config import FovSettings

# Action ids and their (d_row, d_col), as in the env.
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
IDLE = 4
UNREACHABLE = 10_000  # distance of cells a search does not reach
#: The experts by name: ``policy=<name>`` in eval.py, ``train.imitation=<name>`` in train.py.
EXPERTS = ("reactive", "fov_replan", "goal_replan", "field_replan")
#: Value offset of :func:`goal_replan_actions`: above every goal distance, so cells the goal reaches
#: have value ``GOAL_VALUE - distance >= 0``.
GOAL_VALUE = 1 << 20


def _shift(x: torch.Tensor, dr: int, dc: int, fill: float | bool) -> torch.Tensor:
    """``out[..., r, c] = x[..., r + dr, c + dc]`` for (N, S, S) ``x``; cells past the edge get ``fill``."""
    out = torch.full_like(x, fill)
    s = x.shape[-1]
    rs, re = max(0, -dr), s - max(0, dr)
    cs, ce = max(0, -dc), s - max(0, dc)
    out[..., rs:re, cs:ce] = x[..., rs + dr : re + dr, cs + dc : ce + dc]
    return out


def dilate4(mask: torch.Tensor) -> torch.Tensor:
    """(N, S, S) bool: ``mask`` or a 4-neighbour of it."""
    out = mask.clone()
    for dr, dc in MOVES[:4]:
        out |= _shift(mask, dr, dc, False)
    return out


def progress_field(
    passable: torch.Tensor, value: torch.Tensor, iterations: int | None = None
) -> torch.Tensor:
    """(N, S, S) long ``V(c) = max_t value(t) - dist(c, t)`` over cells ``t`` with ``value >= 0``, where
    ``dist`` is the 4-connected distance inside the window over ``passable`` cells (both (N, S, S));
    cells that reach no such ``t`` get ``-UNREACHABLE``.

    With ``value`` the guidance index of the cells ahead, ``V`` is the best guidance index a robot on
    ``c`` can reach, less the steps it takes: it grows by one per step along the guidance and more
    along a shortcut. Runs at most ``S * S // 2`` relaxation sweeps (any path inside the window) and
    stops once nothing changes.
    """
    s = passable.shape[-1]
    iterations = s * s // 2 if iterations is None else iterations
    floor = float(-UNREACHABLE)
    blocked = ~passable
    field = torch.where((value >= 0) & passable, value, -UNREACHABLE).to(torch.float32)
    for _ in range(iterations):
        p = F.pad(field, (1, 1, 1, 1), value=floor)  # (N, S + 2, S + 2)
        nbr = torch.maximum(
            torch.maximum(p[:, :-2, 1:-1], p[:, 2:, 1:-1]), torch.maximum(p[:, 1:-1, :-2], p[:, 1:-1, 2:])
        )
        best = torch.where(blocked, floor, torch.maximum(nbr.sub_(1), field))
        if torch.equal(best, field):
            break
        field = best
    field = field.clamp_min_(floor)
    return field.to(torch.int64)


def _neighbour_values(x: torch.Tensor) -> torch.Tensor:
    """(N, 5) values of (N, S, S) ``x`` at the centre's neighbours in action order (idle: the centre)."""
    h = x.shape[-1] // 2
    return torch.stack([x[:, h + dr, h + dc] for dr, dc in MOVES], 1)


def safe_cells(static: torch.Tensor, moving: torch.Tensor) -> torch.Tensor:
    """(N, S, S) bool cells the robot may step onto this step: free of static obstacles and neither
    occupied by a visible moving obstacle nor next to one."""
    return ~static & ~dilate4(moving)


def reactive_actions(
    observation: torch.Tensor, moving_value: float = FovSettings.moving_value
) -> torch.Tensor:
    """The reactive rule on the latest frame of observations (N, 2 * N_t, S, S): (N,) long actions.
    ``moving_value`` is the view value of a moving obstacle (``fov.moving_value``).

    Step onto an adjacent guidance cell ahead (value 1) or the goal (2), in action order, when it is
    safe (:func:`safe_cells`); otherwise idle.
    """
    view, guide = observation[:, -2], observation[:, -1]
    static, moving = view == 1.0, view == moving_value
    ahead = (guide == 1.0) | (guide == 2.0)
    ok = _neighbour_values(ahead & safe_cells(static, moving))  # (N, 5)
    ok[:, IDLE] = False
    goal = _neighbour_values(guide == 2.0) & ok
    choice = torch.where(goal.any(1), goal.to(torch.int8).argmax(1), ok.to(torch.int8).argmax(1))
    return torch.where(ok.any(1), choice, torch.full_like(choice, IDLE))


def fov_replan_actions(
    static: torch.Tensor, moving: torch.Tensor, guide_index: torch.Tensor, progress: torch.Tensor
) -> torch.Tensor:
    """The batched local replanner: (N,) long actions.

    The plan avoids the cells of visible moving obstacles (:func:`progress_field` over the free cells
    with the guidance indices ahead as values, the goal included); the first step must be safe
    (:func:`safe_cells`). The robot takes the safe step with the highest progress value when it beats
    staying, else idles. With no guidance cell ahead in view (lost) it heads for the furthest visible
    guidance cell of any kind.

    Args:
        static: (N, S, S) bool static obstacles or outside the map, in window coordinates.
        moving: (N, S, S) bool cells of visible moving obstacles.
        guide_index: (N, S, S) long index of each window cell along the guidance (-1 off it).
        progress: (N,) long highest guidance index reached.
    """
    return first_best(fov_replan_scores(static, moving, guide_index, progress))


def fov_replan_scores(
    static: torch.Tensor, moving: torch.Tensor, guide_index: torch.Tensor, progress: torch.Tensor
) -> torch.Tensor:
    """(N, 5) long scores of :func:`fov_replan_actions` (its arguments): the progress value of each
    move's cell (below ``-UNREACHABLE`` for an unsafe one) and of the centre for idle."""
    n, s = static.shape[0], static.shape[-1]
    h = s // 2
    ahead = guide_index > progress.view(n, 1, 1)
    lost = ~ahead.view(n, -1).any(1).view(n, 1, 1)
    value = torch.where(ahead | lost, guide_index, -1)
    passable = ~static & ~moving
    passable[:, h, h] = True  # the robot's own cell
    return _safe_scores(progress_field(passable, value), safe_cells(static, moving))


def goal_replan_actions(
    static: torch.Tensor, moving: torch.Tensor, goal_dist: torch.Tensor, reach: torch.Tensor | None = None
) -> torch.Tensor:
    """The privileged local replanner: (N,) long actions.

    :func:`progress_field` with the value ``GOAL_VALUE - goal_dist`` of the goal and of the window's
    edge cells, over the cells free of static and visible moving obstacles: ``V(c)`` is minus the
    shortest distance to the goal around the visible obstacles inside the window, then on the static
    map. The robot takes the safe step with
    the highest ``V`` when it beats staying, else idles. A step is safe when it is free and no obstacle
    can be on it after the step: with ``reach`` (the cells each obstacle may occupy next, from its
    route) exactly those cells are avoided, so the robot may pass an obstacle side by side; without it,
    every cell next to an obstacle (:func:`safe_cells`).

    Args:
        static: (N, S, S) bool static obstacles or outside the map, in window coordinates.
        moving: (N, S, S) bool cells of visible moving obstacles.
        goal_dist: (N, S, S) long static 4-connected distance of each window cell to the goal (-1 on
            static cells, outside the map and cut off from the goal).
        reach: (N, S, S) bool cells a moving obstacle may stand on after this step, or None.
    """
    return first_best(goal_replan_scores(static, moving, goal_dist, reach))


def goal_replan_scores(
    static: torch.Tensor, moving: torch.Tensor, goal_dist: torch.Tensor, reach: torch.Tensor | None = None
) -> torch.Tensor:
    """(N, 5) long scores of :func:`goal_replan_actions` (its arguments): ``V`` of each move's cell
    (below ``-UNREACHABLE`` for an unsafe one) and of the centre for idle."""
    s = static.shape[-1]
    h = s // 2
    # Sources: the goal and the window's edge cells (a route to the goal leaves the window there); any
    # other cell as a source would let V ignore the obstacles between it and the robot.
    edge = torch.zeros(s, s, dtype=torch.bool, device=static.device)
    edge[0], edge[-1], edge[:, 0], edge[:, -1] = True, True, True, True
    source = (goal_dist >= 0) & (edge | (goal_dist == 0))
    value = torch.where(source, GOAL_VALUE - goal_dist, -1)
    passable = ~static & ~moving
    passable[:, h, h] = True
    field = progress_field(passable, value)
    return _safe_scores(field, safe_cells(static, moving) if reach is None else ~static & ~reach)


def escape_actions(
    static: torch.Tensor,
    moving: torch.Tensor,
    frozen: torch.Tensor,
    avoid: torch.Tensor,
    goal_dist: torch.Tensor,
) -> torch.Tensor:
    """The step of a frozen-obstacle escape: (N,) long actions.

    :func:`goal_replan_actions` with the ``frozen`` obstacles (moving obstacles that have not moved for a
    while) and the ``avoid`` cells (those the escape has stood on, which an obstacle it held up may enter
    next) as static walls: the plan goes around them, and the robot may step next to a frozen obstacle
    (never onto one), while it keeps off the cells of and next to the other moving obstacles.

    Args:
        static: (N, S, S) bool static obstacles or outside the map, in window coordinates.
        moving: (N, S, S) bool cells of visible moving obstacles (``frozen`` among them).
        frozen: (N, S, S) bool cells of the visible obstacles taken as walls.
        avoid: (N, S, S) bool cells the robot must not step onto.
        goal_dist: (N, S, S) long static goal distance of each window cell (-1 where none).
    """
    return first_best(goal_replan_scores(static | frozen | avoid, moving & ~frozen, goal_dist))


def _safe_scores(field: torch.Tensor, safe: torch.Tensor) -> torch.Tensor:
    """(N, 5) ``field`` at the centre's neighbours in action order (idle: the centre), with the moves onto
    cells not ``safe`` scored below every reachable value."""
    cand = _neighbour_values(field)
    ok = _neighbour_values(safe)
    cand[:, :4] = torch.where(ok[:, :4], cand[:, :4], -UNREACHABLE - 1)
    return cand


def _improving(cand: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    move_best = cand[:, :4].max(1)  # the first maximal index on ties
    improve = (move_best.values > cand[:, IDLE]) & (move_best.values > -UNREACHABLE)
    return move_best, improve


def first_best(cand: torch.Tensor) -> torch.Tensor:
    """(N,) long actions from (N, 5) scores: the first best-scored move (action order) when it beats
    idling and is reachable, else idle."""
    move_best, improve = _improving(cand)
    return torch.where(improve, move_best.indices, torch.full_like(move_best.indices, IDLE))


def best_set(cand: torch.Tensor) -> torch.Tensor:
    """(N, 5) bool every action :func:`first_best` could equally have taken: all best-scored moves when
    they beat idling, else idle alone."""
    move_best, improve = _improving(cand)
    moves = (cand[:, :4] == move_best.values.unsqueeze(1)) & improve.unsqueeze(1)
    return torch.cat([moves, ~improve.unsqueeze(1)], 1)


def expert_scores(name: str, env: Any, td: Any) -> torch.Tensor:
    """(N, 5) long scores of replanning expert ``name`` (``fov_replan``, ``goal_replan`` or
    ``field_replan``) for a batched env's current state: :func:`first_best` of them is its action."""
    obs = td.get("observation")
    view = obs[:, -2]
    static, moving = view == 1.0, view == env.moving_value
    if name == "fov_replan":
        return fov_replan_scores(static, moving, env.window_guidance_index(), env.state().progress)
    if name in ("goal_replan", "field_replan"):
        reach = env.window_obstacle_reach() if name == "goal_replan" else None
        return goal_replan_scores(static, moving, env.window_goal_distance(), reach)
    raise ValueError(f"no replanning expert named {name!r}")


def expert_actions(name: str, env: Any, td: Any) -> torch.Tensor:
    """(N,) long actions of expert ``name`` (one of :data:`EXPERTS`) for a batched env's current state.

    ``td`` is the env's latest output (its ``"observation"``); ``env`` is a
    :class:`hybridnav.env.GridNavEnv` (read for ``moving_value``, ``window_guidance_index()``,
    ``window_goal_distance()``, ``window_obstacle_reach()`` and ``state().progress``; duck-typed, so this
    module stays free of TorchRL).
    """
    if name == "reactive":
        return reactive_actions(td.get("observation"), env.moving_value)
    if name in EXPERTS:
        return first_best(expert_scores(name, env, td))
    raise ValueError(f"no expert named {name!r} (known: {list(EXPERTS)})")


def expert_label(name: str, env: Any, td: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """Expert ``name``'s (N,) long actions (:func:`expert_actions`) and (N, 5) bool every action it rates
    best (:func:`best_set`; ``reactive`` has one per state), from one search."""
    if name == "reactive":
        action = reactive_actions(td.get("observation"), env.moving_value)
        return action, F.one_hot(action, len(MOVES)).bool()
    if name in EXPERTS:
        scores = expert_scores(name, env, td)
        return first_best(scores), best_set(scores)
    raise ValueError(f"no expert named {name!r} (known: {list(EXPERTS)})")
