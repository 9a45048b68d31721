"""Periodic greedy evaluation during training, on a fixed seeded set of worlds disjoint from training."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from hybridnav.config import WorldSettings
from hybridnav.env import GridNavEnv
from hybridnav.worlds import Worlds


@dataclass
class EvalResult:
    success_rate: float
    collision_rate: float
    episode_reward: float
    episode_length: float
    image: np.ndarray | None = None  # (H_px, W_px, 3) uint8, the first episode drawn


def _renderer():
    """``hybridnav.rendering`` when importable (it draws the eval image), else None."""
    try:
        from hybridnav import rendering
    except ImportError:
        return None
    return rendering


class GreedyEvaluator:
    """One episode on each of ``episodes`` fixed worlds, seeded ``seed`` (use one distinct from training).

    The eval env has a pool of exactly ``episodes`` worlds; before every evaluation it is reseeded, so
    each evaluation sees the same worlds. Each env runs its first episode to its end (goal, collision
    or the step limit); the returned rates are over those episodes. With ``worlds`` (hand-built) env
    ``i`` plays world ``i % worlds.size`` instead.
    """

    def __init__(
        self,
        world: WorldSettings,
        episodes: int,
        seed: int,
        device: torch.device | str = "cpu",
        worlds: Worlds | None = None,
    ):
        settings = replace(world, seed=seed, map=replace(world.map, pool_size=episodes, pool_reuse=1))
        self.env = GridNavEnv(settings, num_envs=episodes, device=device, worlds=worlds)
        self.seed = seed
        self.episodes = episodes

    @torch.no_grad()
    def run(self, policy: TensorDictModule, image: bool = False) -> EvalResult:
        env = self.env
        env.set_seed(self.seed)
        n = self.episodes
        td = env.reset()
        finished = torch.zeros(n, dtype=torch.bool, device=env.device)
        success = torch.zeros_like(finished)
        collided = torch.zeros_like(finished)
        ret = torch.zeros(n, device=env.device)
        length = torch.zeros(n, dtype=torch.long, device=env.device)
        rendering = _renderer() if image else None
        trace = _TraceRecorder(env) if rendering is not None else None
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(env.max_steps):
                td = env.step(policy(td))
                nxt = td.get("next")
                active = ~finished
                ret += nxt.get("reward").squeeze(-1) * active
                length += active.long()
                collided |= nxt.get("collision").squeeze(-1) & active
                done = nxt.get("done").squeeze(-1) & active
                success |= nxt.get("success").squeeze(-1) & done
                if trace is not None and bool(active[0]):
                    trace.record()
                finished |= done
                if bool(finished.all()):
                    break
                td = step_mdp(td)
        img = None
        if trace is not None:
            outcome = "success" if success[0] else ("collision" if collided[0] else "timeout")
            img = rendering.render_episode_image(trace.trace(f"eval | {outcome} in {int(length[0])} steps"))
        return EvalResult(
            success_rate=float(success.float().mean()),
            collision_rate=float(collided.float().mean()),
            episode_reward=float(ret.mean()),
            episode_length=float(length.float().mean()),
            image=img,
        )


class _TraceRecorder:
    """Positions of env 0's robot and moving obstacles, for :mod:`hybridnav.rendering`.

    HOOK (issue 4): the eval image uses ``hybridnav.rendering.EpisodeTrace`` /
    ``render_episode_image``; when that module is not importable the image is skipped.
    """

    def __init__(self, env: GridNavEnv):
        self.env = env
        self.robot = [env.pos[0].cpu().numpy().copy()]
        self.obstacles = [self._obstacles()]

    def _obstacles(self) -> np.ndarray:
        cell = self.env.obstacles.cell[0].cpu().numpy()  # (K,) flat cells
        return np.stack([cell // self.env.width, cell % self.env.width], 1)

    def record(self) -> None:
        self.robot.append(self.env.pos[0].cpu().numpy().copy())
        self.obstacles.append(self._obstacles())

    def trace(self, title: str):
        from hybridnav.rendering import EpisodeTrace

        env = self.env
        wid = int(env.world_id[0])
        goal = int(env.goal[0])
        return EpisodeTrace(
            blocked=env.worlds.blocked[wid].cpu().numpy().astype(bool),
            robot=np.stack(self.robot),
            obstacles=np.stack(self.obstacles),
            guidance=env.guidance_path(0),
            goal=(goal // env.width, goal % env.width),
            title=title,
            fov=env.fov,
        )
