"""Eq. 1 of the paper, batched, under hybridnav's reading of it.

Each guidance cell has an index along P_g (start = 0, goal = L). ``progress`` is the highest index the
robot has reached; cells up to it are *paid*. For a step that neither collides nor reaches the goal:

* onto cell ``progress + 1`` straight from cell ``progress``: ``r2`` (moving along the guidance);
* onto an unpaid guidance cell ``j`` after having left the path: ``r1 + N_e * r3`` with
  ``N_e = j - progress``, the number of guidance cells between the exit point and the re-entry point
  (the re-entry cell included), i.e. the cells that rejoining consumes;
* anything else (a free cell off the path, a paid cell, idling anywhere): ``r1``.

Reaching the goal pays ``r_terminal``; a collision pays ``r_collision`` (collision wins over the goal).
With ``guidance.reward = false`` the two guidance cases pay ``r1`` like any other step. Every cell pays
its guidance reward at most once, so the guidance terms of an episode sum to at most ``r2 * L``.

**Re-anchored guidance** (``guidance.replan = true``, :func:`descent_reward`). The guidance is then the
shortest static path from the robot's *current* cell, so "the next guidance cell" is any neighbour one
move closer to the goal on the static map, and "rejoining" has no meaning (the robot is always on its
path). Eq. 1 is read with ``best``, the lowest static distance to the goal reached so far this episode
(the start's distance ``L`` at the reset), in place of ``progress``:

* a step onto a cell whose distance is below ``best`` (a new minimum): ``r2``;
* anything else (a step away from the goal, back over ground already covered, idling): ``r1``.

Reaching the goal and colliding pay ``r_terminal`` and ``r_collision`` as above (a colliding robot
stays put, so it reaches no new minimum). Every distance level pays at most once, so a robot cannot
farm ``r2`` by walking back and forth or around a loop, and the guidance terms sum to at most
``r2 * (L - 1)`` (the last level is the goal, paid ``r_terminal``): exactly what an optimal walker
earns under either reading. With ``guidance.reward = false`` every such step pays ``r1``.
"""

from __future__ import annotations

import torch

from hybridnav.config import RewardSettings


def _terminal_and_collision(
    reward: torch.Tensor, at_goal: torch.Tensor, collision: torch.Tensor, rewards: RewardSettings
) -> torch.Tensor:
    """``reward`` (N,) with r_terminal on the goal and r_collision on a collision (which wins)."""
    reward = torch.where(at_goal, torch.full_like(reward, rewards.r_terminal), reward)
    return torch.where(collision, torch.full_like(reward, rewards.r_collision), reward)


def guidance_reward(
    prev_index: torch.Tensor,
    new_index: torch.Tensor,
    progress: torch.Tensor,
    collision: torch.Tensor,
    at_goal: torch.Tensor,
    rewards: RewardSettings,
    pay_guidance: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reward (N,) float and the new progress (N,) long.

    Args:
        prev_index: (N,) long guidance index of the cell the robot left (-1 off the path).
        new_index: (N,) long guidance index of the cell it is on after the step (-1 off the path).
        progress: (N,) long highest guidance index reached so far.
        collision: (N,) bool.
        at_goal: (N,) bool robot on the goal after the step (and no collision).
    """
    advance = (new_index > progress) & ~collision
    new_progress = torch.where(advance, new_index, progress)
    reward = torch.full(progress.shape, rewards.r1, dtype=torch.float32, device=progress.device)
    if pay_guidance:
        along = advance & (prev_index == progress) & (new_index == progress + 1)
        rejoin = advance & ~along
        n_e = (new_index - progress).to(torch.float32)
        reward = torch.where(along, torch.full_like(reward, rewards.r2), reward)
        reward = torch.where(rejoin, rewards.r1 + n_e * rewards.r3, reward)
    return _terminal_and_collision(reward, at_goal, collision, rewards), new_progress


def descent_reward(
    new_dist: torch.Tensor,
    best_dist: torch.Tensor,
    collision: torch.Tensor,
    at_goal: torch.Tensor,
    rewards: RewardSettings,
    pay_guidance: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 1 with re-anchored guidance: reward (N,) float and the new best distance (N,) long.

    Args:
        new_dist: (N,) long static distance to the goal of the cell the robot is on after the step.
        best_dist: (N,) long lowest distance reached so far this episode.
        collision: (N,) bool.
        at_goal: (N,) bool robot on the goal after the step (and no collision).
    """
    closer = (new_dist < best_dist) & ~collision
    new_best = torch.where(closer, new_dist, best_dist)
    reward = torch.full(best_dist.shape, rewards.r1, dtype=torch.float32, device=best_dist.device)
    if pay_guidance:
        reward = torch.where(closer, torch.full_like(reward, rewards.r2), reward)
    return _terminal_and_collision(reward, at_goal, collision, rewards), new_best
