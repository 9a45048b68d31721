"""The episode runner: a policy on a batched env over one pool of worlds, one episode per world.

The env draws worlds from a seeded queue, a permutation of its pool (``map.pool_reuse = 1``). The
runner resets envs one at a time as they finish and never draws past the end of the pool, so the
``i``-th episode is always the ``i``-th world of the queue: the same worlds, in the same order, for
every policy and every ``eval.num_envs``. (What differs between policies are the obstacles'
wait-or-reverse draws, which depend on how long each episode lasts.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDict

from hybridnav.env.grid_env import GridNavEnv
from hybridnav.evaluation.metrics import EpisodeRecord
from hybridnav.evaluation.policies import Policy
from hybridnav.rendering import EpisodeTrace


@dataclass
class RunResult:
    """Episodes of one pool, in episode order, and the time the policy took to decide."""

    records: list[EpisodeRecord] = field(default_factory=list)
    traces: list[EpisodeTrace] = field(default_factory=list)  # the first ``record`` episodes
    policy_seconds: float = 0.0  # decision time charged to the episodes' steps (see run_episodes)


def outcome_title(policy: str, record: EpisodeRecord) -> str:
    """Title line naming the outcome of an episode."""
    if record.success:
        what = f"success in {record.steps} steps (optimal {record.optimal_length})"
    elif record.collision:
        what = f"collision at step {record.steps}"
    else:
        what = f"timeout after {record.steps} steps"
    return f"{policy} | episode {record.episode} | {what} | return {record.ret:g}"


def _cells_rc(cells: np.ndarray, width: int) -> np.ndarray:
    return np.stack([cells // width, cells % width], -1)


def run_episodes(
    env: GridNavEnv,
    policy: Policy,
    episodes: int,
    *,
    first_episode: int = 0,
    seed: int = 0,
    record: int = 0,
    progress=None,
) -> RunResult:
    """Run ``episodes`` episodes (at most the env's pool size) and return their records.

    Args:
        env: a freshly built or reseeded env whose pool holds at least ``episodes`` worlds and whose
            queue has not been drawn from yet; ``env.num_envs <= episodes``.
        policy: what acts.
        episodes: how many episodes, one per world drawn.
        first_episode: index of the first episode in the whole evaluation (for records and titles).
        seed: the seed the env's pool was generated with (written to every record).
        record: keep a trace for episodes with global index ``< record`` (for pictures).
        progress: optional ``tqdm`` bar, advanced by one per finished episode.

    ``RunResult.policy_seconds`` is the wall time of the policy's decisions for the episodes' steps:
    the whole call for a policy that decides only for live envs, the live envs' share of the call
    for a batched one (``policy.batched``).
    """
    n = env.num_envs
    if episodes < n:
        raise ValueError(
            f"run_episodes: {episodes} episodes for {n} envs; use at most as many envs as episodes"
        )
    if episodes > env.worlds.size:
        raise ValueError(
            f"run_episodes: {episodes} episodes but the env's pool holds {env.worlds.size} worlds"
        )
    width = env.width
    result = RunResult()
    td = env.reset()
    episode = torch.arange(n) + first_episode  # (N,) global episode index of each env
    drawn = n
    active = torch.ones(n, dtype=torch.bool)
    ret = torch.zeros(n, dtype=torch.float64)
    collided = torch.zeros(n, dtype=torch.bool)
    world = env.world_id.clone()
    traces: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    finished: list[EpisodeRecord] = []
    finished_traces: dict[int, EpisodeTrace] = {}

    def start_traces(ids: torch.Tensor) -> None:
        for i in ids.tolist():
            if int(episode[i]) < record:
                traces[i] = (
                    [env.pos[i].cpu().numpy().copy()],
                    [_cells_rc(env.obstacles.cell[i].cpu().numpy(), width)],
                )

    all_ids = torch.arange(n)
    policy.reset(env, all_ids.to(env.device))
    start_traces(all_ids)
    while bool(active.any()):
        t0 = time.perf_counter()
        action = policy.act(env, td, active.to(env.device))
        spent = time.perf_counter() - t0
        n_active = int(active.sum())
        # A batched policy decides for all N envs at once: charge each live env 1/N of the call,
        # so envs idling after their last episode do not inflate the time per decision.
        result.policy_seconds += spent * n_active / n if policy.batched else spent
        td.set("action", action)
        out = env.step(td)["next"]
        ret += torch.where(active, out["reward"].reshape(n).cpu().double(), 0.0)
        collided |= out["collision"].reshape(n).cpu() & active
        done = out["done"].reshape(n).cpu() & active
        for i, (robot, obs) in traces.items():
            if active[i]:
                robot.append(env.pos[i].cpu().numpy().copy())
                obs.append(_cells_rc(env.obstacles.cell[i].cpu().numpy(), width))
        ended = done.nonzero().squeeze(1)
        if ended.numel():
            success = out["success"].reshape(n).cpu()
            truncated = out["truncated"].reshape(n).cpu()
            w = env.worlds
            for i in ended.tolist():
                wid = int(world[i])
                start, goal = int(w.start[wid]), int(w.goal[wid])
                rec = EpisodeRecord(
                    episode=int(episode[i]),
                    seed=seed,
                    world=wid,
                    success=bool(success[i]),
                    collision=bool(collided[i]),
                    timeout=bool(truncated[i]),
                    steps=int(env.steps[i]),
                    optimal_length=int(w.path_len[wid]),
                    manhattan=abs(start // width - goal // width) + abs(start % width - goal % width),
                    ret=float(ret[i]),
                )
                finished.append(rec)
                if i in traces:
                    robot, obs = traces.pop(i)
                    finished_traces[rec.episode] = EpisodeTrace(
                        blocked=w.blocked[wid].cpu().numpy(),
                        robot=np.stack(robot),
                        obstacles=np.stack(obs),
                        guidance=_cells_rc(w.path[wid, : rec.optimal_length + 1].cpu().numpy(), width),
                        goal=(goal // width, goal % width),
                        title=outcome_title(policy.name, rec),
                        fov=env.fov,
                        outcome="success" if rec.success else "collision" if rec.collision else "timeout",
                    )
                if progress is not None:
                    progress.update(1)
            # Restart finished envs on the next worlds of the queue, never past the pool.
            restart = ended[: max(0, episodes - drawn)]
            active[ended] = False
            if restart.numel():
                mask = torch.zeros(n, dtype=torch.bool)
                mask[restart] = True
                episode[restart] = torch.arange(restart.numel()) + first_episode + drawn
                drawn += restart.numel()
                td = env.reset(TensorDict({"_reset": mask.unsqueeze(1).to(env.device)}, batch_size=[n]))
                world[restart] = env.world_id[restart.to(env.device)].cpu()
                ret[restart] = 0.0
                collided[restart] = False
                active[restart] = True
                policy.reset(env, restart.to(env.device))
                start_traces(restart)
                continue
        td = out
    result.records = sorted(finished, key=lambda r: r.episode)
    result.traces = [finished_traces[k] for k in sorted(finished_traces)]
    return result
