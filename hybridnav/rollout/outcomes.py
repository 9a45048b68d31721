"""Why an episode ended: the outcome classes of ``episodes.csv`` and ``eval.json`` (torch only).

Every episode gets exactly one class, in this order of precedence:

* ``success``: the robot reached the goal (with ``env.collision_ends_episode = false`` also after a
  collision; the episode did not fail);
* else, if the robot collided, the kind of its first collision (:func:`collision_kind`):

  - ``collision_static``: it moved into a static obstacle or off the map;
  - ``collision_moving_stayed``: onto a cell where a moving obstacle stood and stayed;
  - ``collision_moving_entered``: into a cell a moving obstacle entered in that same step;
  - ``collision_moving_swap``: robot and obstacle swapped cells (the obstacles' conflict rule keeps
    them off the robot's cell, so this should never happen; it is counted, not assumed away);

* else the episode was truncated by the step limit, and at its end the robot was

  - ``timeout_lost``: lost, no unreached guidance cell (index > ``env.progress``) nor the goal
    inside its S x S field of view (:func:`guidance_in_view`; read from the env's guidance state,
    not from the observation, so it means the same with ``guidance.observe = false``). With
    ``guidance.replan`` the guidance is re-anchored at the robot's cell, so no robot is ever lost;
  - ``timeout_stuck``: stuck, it occupied at most :data:`STUCK_MAX_CELLS` distinct cells after each
    of its last ``min(STUCK_WINDOW, steps)`` steps (idling, or cycling over a few cells;
    :func:`distinct_recent_cells`);
  - ``timeout_wander``: any other timeout (it kept moving over more cells with guidance in view).

Lost goes before stuck: a robot that sees no guidance has nothing to follow, whatever it does.

Everything here is a pure function of tensors, batched over envs; the episode runner
(:mod:`hybridnav.rollout.runner`) feeds it the env's state before and after each step.
"""

from __future__ import annotations

import torch

from hybridnav.maps.cells import cell_to_rc, rc_to_cell

OUTCOMES = (
    "success",
    "collision_static",
    "collision_moving_entered",
    "collision_moving_stayed",
    "collision_moving_swap",
    "timeout_lost",
    "timeout_stuck",
    "timeout_wander",
)
COLLISION_OUTCOMES = OUTCOMES[1:5]
TIMEOUT_OUTCOMES = OUTCOMES[5:]

SUCCESS, STATIC, ENTERED, STAYED, SWAP, LOST, STUCK, WANDER = range(len(OUTCOMES))
NO_COLLISION = -1  #: :func:`collision_kind` of a safe move

STUCK_WINDOW = 50  #: steps looked back over at the end of a timeout to decide "stuck"
STUCK_MAX_CELLS = 4  #: at most this many distinct cells over that window counts as stuck


def collision_kind(
    pos: torch.Tensor,
    target: torch.Tensor,
    obstacles_before: torch.Tensor,
    obstacles_after: torch.Tensor,
    blocked: torch.Tensor,
) -> torch.Tensor:
    """The kind of collision of each robot move, as an index into :data:`OUTCOMES`.

    Args:
        pos: (N, 2) long (row, col) of the robot before the step.
        target: (N, 2) long cell it moved to, ``pos + MOVES[action]`` (may be off the map).
        obstacles_before: (N, K) long flat cells of the moving obstacles before the step.
        obstacles_after: (N, K) long flat cells after the step.
        blocked: (N, H, W) bool static map of each env's world.

    Returns:
        (N,) long: :data:`STATIC` (a static cell or off the map), :data:`STAYED` (the target holds an
        obstacle that was already there), :data:`ENTERED` (an obstacle moved onto the target this
        step), :data:`SWAP` (an obstacle moved from the target onto the robot's cell), else
        :data:`NO_COLLISION`; in that order of precedence.
    """
    n, h, w = blocked.shape
    row, col = target[:, 0], target[:, 1]
    off = (row < 0) | (row >= h) | (col < 0) | (col >= w)  # (N,)
    cell = rc_to_cell(row.clamp(0, h - 1), col.clamp(0, w - 1), w)  # (N,) flat target, clamped where off
    static = off | blocked.reshape(n, h * w).gather(1, cell.unsqueeze(1)).squeeze(1)
    here = rc_to_cell(pos[:, 0], pos[:, 1], w).unsqueeze(1)  # (N, 1)
    there = cell.unsqueeze(1)  # (N, 1)
    onto = obstacles_after == there  # (N, K)
    was_there = obstacles_before == there  # (N, K)
    stayed = (onto & was_there).any(1)
    entered = (onto & ~was_there).any(1)
    swap = (was_there & (obstacles_after == here)).any(1)
    kind = torch.full_like(cell, NO_COLLISION)
    kind = torch.where(swap, SWAP, kind)
    kind = torch.where(entered, ENTERED, kind)
    kind = torch.where(stayed, STAYED, kind)
    return torch.where(static, STATIC, kind)


def guidance_in_view(
    pos: torch.Tensor,
    path: torch.Tensor,
    path_len: torch.Tensor,
    progress: torch.Tensor,
    goal: torch.Tensor,
    half: int,
    width: int,
) -> torch.Tensor:
    """(N,) bool: an unreached guidance cell or the goal lies inside the robot's field of view.

    Args:
        pos: (N, 2) long (row, col) of the robot.
        path: (N, L) long flat guidance cells, start (index 0) to goal (index ``path_len``), padded.
        path_len: (N,) long index of the goal on the guidance.
        progress: (N,) long highest guidance index reached (``env.progress``).
        goal: (N,) long flat goal cell.
        half: S // 2, the field of view reaching ``half`` cells each side of the robot.
        width: map width W.
    """
    index = torch.arange(path.shape[1], device=path.device).unsqueeze(0)  # (1, L)
    ahead = (index > progress.unsqueeze(1)) & (index <= path_len.unsqueeze(1))  # (N, L)
    cells = torch.cat([path, goal.unsqueeze(1)], 1)  # (N, L + 1)
    ahead = torch.cat([ahead, torch.ones_like(ahead[:, :1])], 1)  # the goal always counts
    row, col = cell_to_rc(cells, width)
    inside = ((row - pos[:, :1]).abs() <= half) & ((col - pos[:, 1:]).abs() <= half)
    return (ahead & inside).any(1)


def distinct_recent_cells(history: torch.Tensor, steps: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
    """(N,) long number of distinct cells the robot occupied after its last ``min(W, steps)`` steps.

    Args:
        history: (N, W) long ring buffer, the robot's flat cell after step ``t`` (1-based) stored in
            slot ``(t - 1) % W``; slots not written in this episode hold anything.
        steps: (N,) long steps taken in the episode.
        cell: (N,) long the robot's flat cell now (after the last step).
    """
    window = history.shape[1]
    written = torch.arange(window, device=history.device).unsqueeze(0) < steps.unsqueeze(1)  # (N, W)
    recent = torch.where(written, history, cell.unsqueeze(1)).sort(1).values  # unwritten: a repeat
    return 1 + (recent[:, 1:] != recent[:, :-1]).sum(1)


def episode_outcome(
    success: torch.Tensor,
    first_collision: torch.Tensor,
    truncated: torch.Tensor,
    lost: torch.Tensor,
    distinct_cells: torch.Tensor,
) -> torch.Tensor:
    """(n,) long outcome of finished episodes, an index into :data:`OUTCOMES` (precedence in the
    module docstring).

    Args:
        success: (n,) bool reached the goal.
        first_collision: (n,) long :func:`collision_kind` of the first collision, or NO_COLLISION.
        truncated: (n,) bool cut by the step limit.
        lost: (n,) bool ``~guidance_in_view`` at the end.
        distinct_cells: (n,) long :func:`distinct_recent_cells` at the end.

    Raises:
        ValueError: an episode that neither succeeded, collided nor was truncated (it has not ended).
    """
    collided = first_collision != NO_COLLISION
    unended = ~(success | collided | truncated)
    if bool(unended.any()):
        raise ValueError(
            f"episode_outcome: {int(unended.sum())} episode(s) neither succeeded, collided nor timed out"
        )
    timeout = torch.where(lost, LOST, torch.where(distinct_cells <= STUCK_MAX_CELLS, STUCK, WANDER))
    return torch.where(success, SUCCESS, torch.where(collided, first_collision, timeout))
