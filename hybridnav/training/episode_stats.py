"""Training-episode statistics from collected batches (the ``train/*`` scalars): :class:`EpisodeTracker`.

Not the evaluation's metrics (:mod:`hybridnav.rollout.metrics`), which score whole evaluation episodes
from the runner's records; these follow the training envs across collector batches.
"""

from __future__ import annotations

from collections import deque

import torch
from tensordict import TensorDictBase


class EpisodeTracker:
    """Follows every env across batches and reports the episodes that finished in each batch.

    Running sums live here, not in the env, so the env stays a plain ``GridNavEnv`` and the stats are
    exact across batch boundaries. ``collision_rate`` counts episodes with at least one collision (with
    ``env.collision_ends_episode`` that is the episodes that ended in one).
    """

    def __init__(self, window: int = 500):
        self.ret: torch.Tensor | None = None  # (N,) float, reward so far in the running episode
        self.length: torch.Tensor | None = None  # (N,) long, steps so far
        self.collided: torch.Tensor | None = None  # (N,) bool, any collision so far
        self.recent: deque[float] = deque(maxlen=window)  # 1.0 / 0.0 success of the last episodes
        self.episodes = 0

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """Consume a batch (N, T); returns ``train/*`` means over the episodes that ended in it."""
        reward = batch.get(("next", "reward")).squeeze(-1)  # (N, T)
        done = batch.get(("next", "done")).squeeze(-1)  # (N, T)
        success = batch.get(("next", "success")).squeeze(-1)
        collision = batch.get(("next", "collision")).squeeze(-1)
        n, t = reward.shape
        if self.ret is None or self.ret.shape[0] != n:
            self.ret = torch.zeros(n, device=reward.device)
            self.length = torch.zeros(n, dtype=torch.long, device=reward.device)
            self.collided = torch.zeros(n, dtype=torch.bool, device=reward.device)
        rets, lens, succ, coll = [], [], [], []
        for i in range(t):
            self.ret += reward[:, i]
            self.length += 1
            self.collided |= collision[:, i]
            d = done[:, i]
            if d.any():
                rets.append(self.ret[d])
                lens.append(self.length[d])
                succ.append(success[:, i][d])
                coll.append(self.collided[d])
                self.ret = self.ret.masked_fill(d, 0.0)
                self.length = self.length.masked_fill(d, 0)
                self.collided = self.collided & ~d
        if not rets:
            return {}
        succ_all = torch.cat(succ).float()
        self.recent.extend(succ_all.tolist())
        self.episodes += succ_all.numel()
        return {
            "train/success_rate": float(succ_all.mean()),
            "train/collision_rate": float(torch.cat(coll).float().mean()),
            "train/episode_reward": float(torch.cat(rets).mean()),
            "train/episode_length": float(torch.cat(lens).float().mean()),
            "train/episodes": float(succ_all.numel()),
        }

    def state_dict(self) -> dict:
        """The running sums of the episodes in flight and the recent successes (copies: CPU tensors, ints)."""
        return {
            "ret": None if self.ret is None else self.ret.cpu().clone(),
            "length": None if self.length is None else self.length.cpu().clone(),
            "collided": None if self.collided is None else self.collided.cpu().clone(),
            "recent": torch.tensor(list(self.recent), dtype=torch.float64),
            "episodes": self.episodes,
        }

    def load_state_dict(self, state: dict, device: torch.device | str = "cpu") -> None:
        """Continue from :meth:`state_dict`: the episodes in flight keep their sums."""
        for name in ("ret", "length", "collided"):
            value = state[name]
            setattr(self, name, None if value is None else value.to(device))
        self.recent.clear()
        self.recent.extend(state["recent"].tolist())
        self.episodes = int(state["episodes"])

    @property
    def recent_success(self) -> float | None:
        """Success rate over the last ``window`` finished episodes (None before the first)."""
        return sum(self.recent) / len(self.recent) if self.recent else None
