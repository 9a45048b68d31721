"""The episode runner: a policy on a batched env over one pool of worlds, one episode per world.

The env draws worlds from a seeded queue, a permutation of its pool (``map.pool_reuse = 1``). The
runner resets envs one at a time as they finish and never draws past the end of the pool, so the
``i``-th episode is always the ``i``-th world of the queue: the same worlds, in the same order, for
every policy and every ``eval.num_envs``. (What differs between policies are the obstacles'
wait-or-reverse draws, which depend on how long each episode lasts.)

Each record names the episode's outcome class (:mod:`hybridnav.rollout.outcomes`): the runner
keeps, per env, the kind of its first collision (from the env's state before and after the step)
and a ring buffer of the robot's last :data:`~hybridnav.rollout.outcomes.STUCK_WINDOW` cells, all
batched tensor work; when an episode ends it checks whether guidance is in view and classifies.
It reads the env only through its outputs and its read-only state view (:meth:`GridNavEnv.state`).

It is the one episode runner: ``eval.py`` (:func:`hybridnav.evaluation.evaluate`) runs it over its
pools, and training's periodic evaluation runs it over a fixed :class:`EvaluationSet`; both score the
records with :func:`hybridnav.rollout.metrics.summarize`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from hybridnav.config import WorldSettings
from hybridnav.env.grid_env import MOVES, GridNavEnv
from hybridnav.env.state import EnvState
from hybridnav.maps.cells import cell_to_rc
from hybridnav.rendering import EpisodeTrace
from hybridnav.rollout.metrics import EpisodeRecord, summarize
from hybridnav.rollout.outcomes import (
    NO_COLLISION,
    OUTCOMES,
    STUCK_WINDOW,
    collision_kind,
    distinct_recent_cells,
    episode_outcome,
    guidance_in_view,
)
from hybridnav.rollout.policies import LearnedPolicy, Policy
from hybridnav.worlds import Worlds


@dataclass
class RunResult:
    """Episodes of one pool, in episode order, and the time the policy took to decide."""

    records: list[EpisodeRecord] = field(default_factory=list)
    traces: list[EpisodeTrace] = field(default_factory=list)  # the first ``record`` episodes
    policy_seconds: float = 0.0  # decision time charged to the episodes' steps (see run_episodes)

    def metrics(self) -> dict[str, Any]:
        """:func:`~hybridnav.rollout.metrics.summarize` of these episodes (what ``eval.json`` holds)."""
        return summarize(self.records, self.policy_seconds)


def outcome_title(policy: str, record: EpisodeRecord) -> str:
    """Title line naming the outcome of an episode (its class, e.g. ``collision_moving_entered``)."""
    if record.success:
        what = f"success in {record.steps} steps (optimal {record.optimal_length})"
    elif record.collision:
        what = f"{record.outcome} at step {record.steps}"
    else:
        what = f"{record.outcome} after {record.steps} steps"
    return f"{policy} | episode {record.episode} | {what} | return {record.ret:g}"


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
        env: a freshly built or reseeded env whose pool holds at least ``episodes`` worlds (a fixed
            pool of given worlds may hold fewer: they cycle, in order) and whose queue has not been
            drawn from yet; ``env.num_envs <= episodes``.
        policy: what acts.
        episodes: how many episodes, one per world drawn.
        first_episode: index of the first episode in the whole evaluation (for records and titles).
        seed: the seed the env's pool was generated with (written to every record).
        record: keep a trace for episodes with global index ``< record`` (for pictures).
        progress: optional ``tqdm`` bar, advanced by one per finished episode.

    Raises:
        RuntimeError: the env reports a collision that :func:`~hybridnav.rollout.outcomes.collision_kind`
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
    if episodes > env.pool.size and not env.pool.fixed:
        raise ValueError(f"run_episodes: {episodes} episodes but the env's pool holds {env.pool.size} worlds")
    result = RunResult()
    td = env.reset()
    book = _Episodes(env, first_episode, record)
    policy.reset(env, torch.arange(n, device=env.device))
    book.start(torch.arange(n), env.state())
    drawn = n
    while bool(book.active.any()):
        action = _timed_act(policy, env, td, book.active, result)
        td.set("action", action)
        before = book.state  # the snapshot of the state the action was chosen in
        out = env.step(td)["next"]
        book.step(before, env.state(), action, out, policy.escape_driving())
        ended = book.ended(out)
        if ended.numel():
            book.finish(ended, out, policy.name, seed, progress, policy.episode_escape_steps())
            # Restart finished envs on the next worlds of the queue, never past the pool.
            restart = ended[: max(0, episodes - drawn)]
            book.active[ended] = False
            if restart.numel():
                td = _restart(env, out, restart)
                book.restart(restart, first_episode + drawn, env.state())
                drawn += restart.numel()
                policy.reset(env, restart.to(env.device))
                continue
        td = out
    result.records = sorted(book.records, key=lambda r: r.episode)
    result.traces = [book.finished_traces[k] for k in sorted(book.finished_traces)]
    return result


def _timed_act(
    policy: Policy, env: GridNavEnv, td: TensorDictBase, active: torch.Tensor, result: RunResult
) -> torch.Tensor:
    """The policy's actions (N,), its decision time charged to ``result.policy_seconds``: a batched
    policy decides for all N envs at once, so each live env is charged 1/N of the call (envs idling
    after their last episode do not inflate the time per decision)."""
    n = env.num_envs
    t0 = time.perf_counter()
    action = policy.act(env, td, active.to(env.device))
    spent = time.perf_counter() - t0
    result.policy_seconds += spent * int(active.sum()) / n if policy.batched else spent
    return action


def _restart(env: GridNavEnv, out: TensorDictBase, restart: torch.Tensor) -> TensorDictBase:
    """Reset the envs ``restart`` (k,) onto the next worlds of the queue. TorchRL's partial reset fills
    the envs it does not reset from the tensordict it is given: the latest output, so that those envs
    keep their current observation."""
    mask = torch.zeros(env.num_envs, dtype=torch.bool)
    mask[restart] = True
    return env.reset(out.clone().set("_reset", mask.unsqueeze(1).to(env.device)))


class _Episodes:
    """The bookkeeping of the N episodes in flight, batched over envs: each env's global episode index,
    return, collision flag, world, the kind of its first collision, a ring buffer of the robot's last
    :data:`STUCK_WINDOW` cells, and the traces of recorded episodes; the finished records."""

    def __init__(self, env: GridNavEnv, first_episode: int, record: int):
        n, dev = env.num_envs, env.device
        self.env, self.record, self.width = env, record, env.width
        self.state = env.state()
        self.episode = torch.arange(n) + first_episode  # (N,) global episode index of each env
        self.active = torch.ones(n, dtype=torch.bool)
        self.ret = torch.zeros(n, dtype=torch.float64)
        self.collided = torch.zeros(n, dtype=torch.bool)
        self.world = self.state.world_id.cpu()  # (N,) pool index of each env's world
        self.moves = torch.tensor(MOVES, dtype=torch.int64, device=dev)  # (5, 2) action -> (d_row, d_col)
        self.first_hit = torch.full((n,), NO_COLLISION, dtype=torch.int64, device=dev)  # 1st collision kind
        self.escape_hit = torch.zeros(n, dtype=torch.bool)  # the first collision came on an escape's step
        self.history = torch.zeros(n, STUCK_WINDOW, dtype=torch.int64, device=dev)  # robot cell after step t
        self.env_ids = torch.arange(n, device=dev)
        # per recorded env: robot cells, obstacle cells, the active obstacle slots (inactive ones are
        # parked off the map all episode and left out of the trace)
        self.traces: dict[int, tuple[list[np.ndarray], list[np.ndarray], np.ndarray]] = {}
        self.records: list[EpisodeRecord] = []
        self.finished_traces: dict[int, EpisodeTrace] = {}

    def start(self, ids: torch.Tensor, st: EnvState) -> None:
        """Start the traces of the envs ``ids`` whose episode is recorded."""
        for i in ids.tolist():
            if int(self.episode[i]) < self.record:
                keep = st.obstacle_active[i].cpu().numpy()
                self.traces[i] = (
                    [st.pos[i].cpu().numpy()],
                    [np.stack(cell_to_rc(st.obstacle_cells[i].cpu().numpy()[keep], self.width), -1)],
                    keep,
                )

    def step(
        self,
        before: EnvState,
        state: EnvState,
        action: torch.Tensor,
        out: TensorDictBase,
        escaping: torch.Tensor | None = None,
    ) -> None:
        """One env step: the robot's cell into its ring slot, the kind of each live episode's first
        collision (and whether ``escaping`` (N,), the envs an escape drove in this step, holds it), the
        returns and the traces."""
        n, dev, active = self.env.num_envs, self.env.device, self.active
        self.state = state
        self.history[self.env_ids, (state.steps - 1) % STUCK_WINDOW] = state.cell
        new_hit = out["collision"].reshape(n) & active.to(dev) & (self.first_hit == NO_COLLISION)
        if bool(new_hit.any()):
            target = before.pos + self.moves[action.to(dev).reshape(n).long()]  # (N, 2)
            kind = collision_kind(
                before.pos, target, before.obstacle_cells, state.obstacle_cells, state.blocked
            )
            if bool((new_hit & (kind == NO_COLLISION)).any()):
                raise RuntimeError(
                    "run_episodes: the env reported a collision that no outcome class explains "
                    "(not a static cell, the map edge or a moving obstacle's cell); env contract changed?"
                )
            self.first_hit = torch.where(new_hit, kind, self.first_hit)
            if escaping is not None:
                self.escape_hit |= (new_hit & escaping.to(dev)).cpu()
        self.ret += torch.where(active, out["reward"].reshape(n).cpu().double(), 0.0)
        self.collided |= out["collision"].reshape(n).cpu() & active
        if self.traces:
            pos_np, cells_np = state.pos.cpu().numpy(), state.obstacle_cells.cpu().numpy()
            for i, (robot, obs, keep) in self.traces.items():
                if active[i]:
                    robot.append(pos_np[i].copy())
                    obs.append(np.stack(cell_to_rc(cells_np[i][keep], self.width), -1))

    def ended(self, out: TensorDictBase) -> torch.Tensor:
        """(k,) the live envs whose episode ended in this step."""
        return (out["done"].reshape(self.env.num_envs).cpu() & self.active).nonzero().squeeze(1)

    def finish(
        self,
        ended: torch.Tensor,
        out: TensorDictBase,
        policy: str,
        seed: int,
        progress,
        escape: torch.Tensor | None = None,
    ) -> None:
        """Classify and record the episodes of the envs ``ended`` (they still hold their episodes' worlds:
        the state describes them); ``escape`` (N,): the escape steps of each env's episode, if any."""
        env, state, width, dev = self.env, self.state, self.width, self.env.device
        n = env.num_envs
        success = out["success"].reshape(n).cpu()
        truncated = out["truncated"].reshape(n).cpu()
        e = ended.to(dev)
        lost = ~guidance_in_view(
            state.pos[e], state.guidance[e], state.path_len[e], state.progress[e], state.goal[e],
            env.half, width,
        )  # fmt: skip
        if (
            env.settings.guidance.replan
        ):  # the guidance shown starts at the robot's cell: always one to follow
            lost[:] = False
        distinct = distinct_recent_cells(self.history[e], state.steps[e], state.cell[e])
        outcome = episode_outcome(
            success[ended].to(dev), self.first_hit[e], truncated[ended].to(dev), lost, distinct
        ).tolist()
        start_cell, goal_cell = state.start.cpu(), state.goal.cpu()
        path_len, steps = state.path_len.cpu(), state.steps.cpu()
        escaped = torch.zeros(n, dtype=torch.int64) if escape is None else escape.cpu()
        for j, i in enumerate(ended.tolist()):
            sr, sc = cell_to_rc(int(start_cell[i]), width)
            gr, gc = cell_to_rc(int(goal_cell[i]), width)
            rec = EpisodeRecord(
                episode=int(self.episode[i]),
                seed=seed,
                world=int(self.world[i]),
                success=bool(success[i]),
                collision=bool(self.collided[i]),
                timeout=bool(truncated[i]),
                outcome=OUTCOMES[outcome[j]],
                steps=int(steps[i]),
                optimal_length=int(path_len[i]),
                manhattan=abs(sr - gr) + abs(sc - gc),
                ret=float(self.ret[i]),
                escape_steps=int(escaped[i]),
                escape_collision=bool(self.escape_hit[i]),
            )
            self.records.append(rec)
            if i in self.traces:
                robot, obs, _ = self.traces.pop(i)
                self.finished_traces[rec.episode] = EpisodeTrace(
                    blocked=state.blocked[i].cpu().numpy(),
                    robot=np.stack(robot),
                    obstacles=np.stack(obs),
                    guidance=state.guidance_rc(i),
                    goal=(gr, gc),
                    title=outcome_title(policy, rec),
                    fov=env.fov,
                    outcome="success" if rec.success else "collision" if rec.collision else "timeout",
                )
            if progress is not None:
                progress.update(1)

    def restart(self, restart: torch.Tensor, next_episode: int, state: EnvState) -> None:
        """The envs ``restart`` (k,) began episodes ``next_episode, next_episode + 1, ...``."""
        self.state = state
        self.episode[restart] = torch.arange(restart.numel()) + next_episode
        self.world[restart] = state.world_id[restart.to(self.env.device)].cpu()
        self.ret[restart] = 0.0
        self.collided[restart] = False
        self.first_hit[restart.to(self.env.device)] = NO_COLLISION
        self.escape_hit[restart] = False
        self.active[restart] = True
        self.start(restart, state)


class EvaluationSet:
    """``episodes`` episodes on a fixed, seeded set of worlds, one per world, scored by :func:`run_episodes`.

    What training's periodic evaluation runs (and chooses ``best.pt`` by): the worlds are a pool of
    ``episodes`` worlds seeded ``seed`` (``map.pool_reuse = 1``, no prefetch), generated the way
    ``eval.py`` generates its own, and the env is reseeded before every :meth:`run`, so every run plays
    the same worlds with the same obstacle draws for the same actions. With ``num_envs = episodes``
    (default) a run scores what ``python eval.py eval.seed=<seed> eval.episodes=<episodes>
    eval.pool_size=<episodes> eval.num_envs=<episodes>`` scores under the same env config. With
    ``worlds`` (hand-built) the envs play those worlds instead, in order, cycling.
    """

    def __init__(
        self,
        world: WorldSettings,
        episodes: int,
        seed: int,
        device: torch.device | str = "cpu",
        *,
        num_envs: int | None = None,
        worlds: Worlds | None = None,
    ):
        if episodes < 1:
            raise ValueError(f"EvaluationSet: episodes must be >= 1, got {episodes!r}")
        pool = replace(world.map, pool_size=episodes, pool_reuse=1, prefetch=False)
        settings = replace(world, seed=seed, map=pool)
        n = episodes if num_envs is None else min(num_envs, episodes)
        self.env = GridNavEnv(settings, num_envs=n, device=device, worlds=worlds)
        self.seed = seed
        self.episodes = episodes

    @torch.no_grad()
    def run(self, policy: Policy | torch.nn.Module, *, record: int = 0, name: str = "learned") -> RunResult:
        """All the episodes of the set under ``policy``: a :class:`Policy`, or a TensorDict module reading
        ``"observation"`` (and ``"action_mask"``) and writing ``"action"``, run greedily as a
        :class:`~hybridnav.rollout.policies.LearnedPolicy` named ``name``. ``record``: keep the
        traces of the first ``record`` episodes."""
        if not isinstance(policy, Policy):
            policy = LearnedPolicy(policy, name)
        self.env.set_seed(self.seed)
        return run_episodes(self.env, policy, self.episodes, seed=self.seed, record=record)

    def close(self) -> None:
        self.env.close()
