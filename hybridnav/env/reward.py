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
"""

from __future__ import annotations

import torch

from hybridnav.config import RewardSettings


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
    reward = torch.where(at_goal, torch.full_like(reward, rewards.r_terminal), reward)
    reward = torch.where(collision, torch.full_like(reward, rewards.r_collision), reward)
    return reward, new_progress
