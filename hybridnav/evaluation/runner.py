"""The episode runner: a policy on a batched env over one pool of worlds, one episode per world.

The env draws worlds from a seeded queue, a permutation of its pool (``map.pool_reuse = 1``). The
runner resets envs one at a time as they finish and never draws past the end of the pool, so the
``i``-th episode is always the ``i``-th world of the queue: the same worlds, in the same order, for
every policy and every ``eval.num_envs``. (What differs between policies are the obstacles'
wait-or-reverse draws, which depend on how long each episode lasts.)

Each record names the episode's outcome class (:mod:`hybridnav.evaluation.outcomes`): the runner
keeps, per env, the kind of its first collision (from the env's state before and after the step)
and a ring buffer of the robot's last :data:`~hybridnav.evaluation.outcomes.STUCK_WINDOW` cells, all
batched tensor work; when an episode ends it checks whether guidance is in view and classifies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from hybridnav.env.grid_env import MOVES, GridNavEnv
from hybridnav.evaluation.metrics import EpisodeRecord
from hybridnav.evaluation.outcomes import (
    NO_COLLISION,
    OUTCOMES,
    STUCK_WINDOW,
    collision_kind,
    distinct_recent_cells,
    episode_outcome,
    guidance_in_view,
)
from hybridnav.evaluation.policies import Policy
from hybridnav.rendering import EpisodeTrace


@dataclass
class RunResult:
    """Episodes of one pool, in episode order, and the time the policy took to decide."""

    records: list[EpisodeRecord] = field(default_factory=list)
    traces: list[EpisodeTrace] = field(default_factory=list)  # the first ``record`` episodes
    policy_seconds: float = 0.0  # decision time charged to the episodes' steps (see run_episodes)


def outcome_title(policy: str, record: EpisodeRecord) -> str:
    """Title line naming the outcome of an episode (its class, e.g. ``collision_moving_entered``)."""
    if record.success:
        what = f"success in {record.steps} steps (optimal {record.optimal_length})"
    elif record.collision:
        what = f"{record.outcome} at step {record.steps}"
    else:
        what = f"{record.outcome} after {record.steps} steps"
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

    Raises:
        RuntimeError: the env reports a collision that :func:`~hybridnav.evaluation.outcomes.collision_kind`
            cannot explain from its state before and after the step (the env's contract changed).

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
    dev = env.device
    moves = torch.tensor(MOVES, dtype=torch.int64, device=dev)  # (5, 2) action -> (d_row, d_col)
    first_hit = torch.full((n,), NO_COLLISION, dtype=torch.int64, device=dev)  # kind of 1st collision
    history = torch.zeros(n, STUCK_WINDOW, dtype=torch.int64, device=dev)  # robot cell after step t
    env_ids = torch.arange(n, device=dev)
    replan = bool(getattr(env.settings.guidance, "replan", False))  # guidance.replan re-anchors P_l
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
        pos_before = env.pos.clone()  # (N, 2)
        cells_before = env.obstacles.cell.clone()  # (N, K)
        out = env.step(td)["next"]
        # Outcome bookkeeping, batched over envs: the robot's cell after this step into its ring
        # slot, and the kind of the first collision of each live episode.
        history[env_ids, (env.steps - 1) % STUCK_WINDOW] = env.robot_cell()
        new_hit = out["collision"].reshape(n) & active.to(dev) & (first_hit == NO_COLLISION)
        if bool(new_hit.any()):
            target = pos_before + moves[action.to(dev).reshape(n).long()]  # (N, 2)
            blocked = env.worlds.blocked[env.world_id]  # (N, H, W)
            kind = collision_kind(pos_before, target, cells_before, env.obstacles.cell, blocked)
            if bool((new_hit & (kind == NO_COLLISION)).any()):
                raise RuntimeError(
                    "run_episodes: the env reported a collision that no outcome class explains "
                    "(not a static cell, the map edge or a moving obstacle's cell); env contract changed?"
                )
            first_hit = torch.where(new_hit, kind, first_hit)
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
            e = ended.to(dev)
            wid_now = env.world_id[e]
            lost = ~guidance_in_view(
                env.pos[e], w.path[wid_now], env.path_len[e], env.progress[e], env.goal[e], env.half, width
            )
            if replan:  # the guidance shown starts at the robot's own cell: it always has one to follow
                lost[:] = False
            distinct = distinct_recent_cells(history[e], env.steps[e], env.robot_cell()[e])
            outcome = episode_outcome(
                success[ended].to(dev), first_hit[e], truncated[ended].to(dev), lost, distinct
            ).tolist()
            for j, i in enumerate(ended.tolist()):
                wid = int(world[i])
                start, goal = int(w.start[wid]), int(w.goal[wid])
                rec = EpisodeRecord(
                    episode=int(episode[i]),
                    seed=seed,
                    world=wid,
                    success=bool(success[i]),
                    collision=bool(collided[i]),
                    timeout=bool(truncated[i]),
                    outcome=OUTCOMES[outcome[j]],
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
                # TorchRL's partial reset fills the envs it does not reset from the tensordict it is
                # given: pass the latest output, so that those envs keep their current observation.
                td = env.reset(out.clone().set("_reset", mask.unsqueeze(1).to(env.device)))
                world[restart] = env.world_id[restart.to(env.device)].cpu()
                ret[restart] = 0.0
                collided[restart] = False
                first_hit[restart.to(dev)] = NO_COLLISION
                active[restart] = True
                policy.reset(env, restart.to(env.device))
                start_traces(restart)
                continue
        td = out
    result.records = sorted(finished, key=lambda r: r.episode)
    result.traces = [finished_traces[k] for k in sorted(finished_traces)]
    return result
