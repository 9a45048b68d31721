"""The training loop: config -> env + collector -> algorithm updates -> logs, evals, checkpoints.

:func:`train` is what ``train.py`` calls; it is importable and runs without Hydra's CLI (pass a
composed config and a run directory).
"""

from __future__ import annotations

import functools
import logging
import math
import signal
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import TransformedEnv

from hybridnav.checkpoint import build_payload, config_differences, load_checkpoint, save_checkpoint
from hybridnav.config import obs_shape
from hybridnav.env import GridNavEnv
from hybridnav.models import RecurrentNetworks, action_spec
from hybridnav.models.precision import full_precision
from hybridnav.rendering import render_episode_image
from hybridnav.rollout.policies import LearnedPolicy
from hybridnav.rollout.runner import EvaluationSet
from hybridnav.training import imitation, run_state
from hybridnav.training.algorithms import build_algorithm
from hybridnav.training.config import RunSettings, run_settings
from hybridnav.training.distributed import make_distributed_collector
from hybridnav.training.episode_stats import EpisodeTracker
from hybridnav.training.optim import DivergedError
from hybridnav.training.resume import plan_resume
from hybridnav.training.run_logger import RunLogger, has_logs
from hybridnav.worlds import Worlds

log = logging.getLogger("hybridnav.train")

# Config nodes that may change when resuming (budget, cadence, device, logging); all else must match.
RESUMABLE_NODES = ("train", "logger", "imitation")  # imitation runs before PPO only, never on resume


@dataclass
class TrainResult:
    frames: int  #: env steps trained on (including those before a resume)
    batches: int
    best_eval_success: float | None
    last_eval_success: float | None
    checkpoint: Path  #: checkpoints/last.pt
    stopped_by: str | None = None  #: "SIGINT" / "SIGTERM" when a signal ended the run early


#: Signals that end a run after the current batch, with a checkpoint: Ctrl-C, a scheduler's SIGTERM,
#: and SIGUSR2, which Slurm sends ``signal_delay_s`` before the time limit (submitit's default).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR2)


class StopRequest:
    """SIGINT / SIGTERM / SIGUSR2 set a flag; the loop checkpoints and stops after the current batch.

    A second signal of any of them gets the previous behaviour (for SIGINT / SIGTERM an immediate exit).
    """

    def __init__(self) -> None:
        self.signal_name: str | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.signal_name = signal.Signals(signum).name
        log.warning("%s: writing a checkpoint after this batch (send again to abort)", self.signal_name)
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def __bool__(self) -> bool:
        return self.signal_name is not None


def _ignore_stop_signals() -> None:
    """Collector worker init: workers ignore :data:`STOP_SIGNALS`. Ctrl-C, and a scheduler's SIGTERM or
    SIGUSR2, reach every process of the job; the trainer handles them (it finishes the batch, writes
    ``last.pt``) and then shuts the workers down, which would otherwise die mid-batch under it."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def _check_shape(payload: dict[str, Any], obs_shape: list[int], why: str) -> None:
    """``why`` (``"cannot resume from <file>"``, ...) when the checkpoint's observation shape is not ours."""
    stored_shape = list(payload["obs_shape"])
    if stored_shape != obs_shape:
        raise ValueError(
            f"{why}: its observation shape is {stored_shape}, this config gives {obs_shape} "
            "(fov.size / fov.stack differ)"
        )


def _shown(diff: list[tuple[str, Any, Any]]) -> str:
    return ", ".join(f"{k}={then!r} (now {now!r})" for k, then, now in diff[:6])


def check_resume(payload: dict[str, Any], config: dict[str, Any], obs_shape: list[int], path: Path) -> None:
    """The checkpoint must come from the same experiment: obs shape, algo, model and every config
    key outside ``train`` / ``logger``. Raises ``ValueError`` naming the file and the keys."""
    _check_shape(payload, obs_shape, f"cannot resume from {path}")
    diff = config_differences(payload["config"], config, skip_nodes=RESUMABLE_NODES)
    if diff:
        shown = _shown(diff)
        what = "model" if any(k.startswith(("model.", "algo.")) for k, _, _ in diff) else "experiment config"
        more = f" and {len(diff) - 6} more" if len(diff) > 6 else ""
        raise ValueError(
            f"cannot resume from {path}: the {what} differs from the checkpoint's: {shown}{more}. "
            "Resume with the original overrides (stored in the checkpoint's 'config'); only train.* and "
            "logger.* may change."
        )


def check_init(payload: dict[str, Any], config: dict[str, Any], obs_shape: list[int], path: Path) -> None:
    """``train.init_from``: the checkpoint's networks must fit this run's: the same observation shape,
    algo name and ``model`` node (everything else, the maps, rewards, mask and budget, may change).
    Raises ``ValueError`` naming the file and the keys."""
    why = f"config key 'train.init_from': cannot start from {path}"
    _check_shape(payload, obs_shape, why)
    stored = payload["config"]
    others = tuple(node for node in set(stored) | set(config) if node != "model")
    diff = config_differences(stored, config, skip_nodes=others)
    diff += config_differences(stored, config, keys=("algo.name",))
    if diff:
        raise ValueError(f"{why}: its networks differ from this config's: {_shown(diff)}")


def _make_collector(
    settings: RunSettings,
    policy: Any,
    env_seed: int,
    device: torch.device,
    worlds: Worlds | None = None,
    frames_left: int = -1,
    transforms: Any = None,
    run_dir: Path | None = None,
):
    t = settings.train
    if t.collector == "distributed":  # frames_left: its workers stop after the run's last batch
        return make_distributed_collector(
            settings, policy, env_seed, device, frames_left, STOP_SIGNALS, worlds, run_dir
        )
    if t.collector == "single":
        env: Any = GridNavEnv(
            replace(settings.world, seed=env_seed), num_envs=t.num_envs, device=device, worlds=worlds
        )
        if transforms is not None:  # model=gru: "is_init" and the recurrent state, carried step to step
            env = TransformedEnv(env, transforms)
        return Collector(
            env,
            policy,
            frames_per_batch=t.frames_per_batch,
            total_frames=-1,
            device=device,
            auto_register_policy_transforms=False,  # the recurrent policy's are passed in (transforms)
            track_traj_ids=False,  # episode stats come from EpisodeTracker
            return_same_td=True,  # no copy of every batch: the loop is done with it before the next one
        )
    world = settings.world
    factories = [
        functools.partial(
            GridNavEnv, replace(world, seed=env_seed + i), num_envs=t.num_envs, device=device, worlds=worlds
        )
        for i in range(t.num_workers)
    ]
    return MultiSyncCollector(
        factories,
        policy,
        frames_per_batch=t.frames_per_batch,
        total_frames=-1,
        device=device,
        cat_results=0,
        init_fn=_ignore_stop_signals,
        auto_register_policy_transforms=False,
    )


def train(cfg: DictConfig | dict[str, Any], run_dir: str | Path, worlds: Worlds | None = None) -> TrainResult:
    """Train as ``cfg`` (the composed root config) says, writing everything under ``run_dir``.

    With ``worlds`` (hand-built worlds, e.g. for learning tests) the training envs and the greedy
    evaluation play exactly those worlds, in order, instead of generating pools (the ``map`` group is
    then ignored, and the checkpoint's config alone does not describe them).

    Raises:
        ValueError / FileNotFoundError: bad config or resume file, before any training starts.
        DivergedError: a loss or parameter became NaN/inf (the last good checkpoint is kept).
    """
    config = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    config.pop("hydra", None)
    settings = run_settings(config)
    t = settings.train
    run_dir = Path(run_dir)
    shape = list(obs_shape(settings.world))  # one observation, [2 * N_t, S, S] (stored as a list)

    plan = plan_resume(t.resume, run_dir)  # train.resume: null, auto (this run dir's last.pt) or a path
    resume = None
    if plan.path is not None:
        resume = load_checkpoint(plan.path)
        check_resume(resume, config, shape, plan.path)
    init = None  # train.init_from: the networks a fresh run starts from
    if t.init_from is not None and resume is None:
        init = load_checkpoint(t.init_from, key="train.init_from")
        check_init(init, config, shape, Path(t.init_from))
    total_batches = math.ceil(t.total_frames / t.frames_per_batch)  # documented: rounded up
    total_frames = total_batches * t.frames_per_batch
    if resume is not None and int(resume["frames"]) >= total_frames:
        if plan.auto:  # a finished run started again (a rerun, a requeued job): nothing left to do
            log.info("nothing to do: %s is at frame %d of %d", plan.path, resume["frames"], total_frames)
            best = resume.get("best_eval_success")
            return TrainResult(int(resume["frames"]), int(resume.get("batches", 0)), best, None, plan.path)
        raise ValueError(
            f"config key 'train.total_frames' ({t.total_frames}) is not above the {resume['frames']} frames "
            f"of checkpoint {plan.path}; raise it to train further"
        )

    device = torch.device(t.device)
    if t.num_threads is not None:
        torch.set_num_threads(t.num_threads)
    torch.manual_seed(settings.seed)
    run = _Run(settings, config, shape, run_dir, total_frames, device, worlds)
    try:
        run.start(resume, plan, init)
        with StopRequest() as stop:
            log.info(
                "training %s for %d frames (%d batches of %d) on %s in %s, run dir %s",
                settings.algo.name, total_frames, total_batches, t.frames_per_batch, device, t.precision,
                run_dir,
            )  # fmt: skip
            stopped_by = run.loop(stop)
            if stopped_by is None:
                run.evaluate()
            run.run_log.flush()
            save_checkpoint(run.last_path, run.payload(last=True))
    finally:
        run.close()
    p = run.progress
    if stopped_by:
        log.warning("stopped by %s at frame %d; checkpoint %s", stopped_by, p.frames, run.last_path)
    else:
        log.info(
            "done: %d frames, eval success %.1f%% (best %.1f%%)", p.frames, 100 * p.last_eval, 100 * p.best
        )
    return TrainResult(p.frames, p.batches, p.best, p.last_eval, run.last_path, stopped_by)


@dataclass
class _Progress:
    """Where a run stands: frames and batches trained, the best and the latest greedy eval success."""

    frames: int = 0
    batches: int = 0
    best: float | None = None
    last_eval: float | None = None


class _Run:
    """One training run's parts and state, in the order :func:`train` uses them: :meth:`start` (resume,
    logger, imitation warm start, collector), :meth:`loop` (collect, update, log, evaluate,
    checkpoint), :meth:`evaluate`, :meth:`payload`, :meth:`close`."""

    def __init__(
        self,
        settings: RunSettings,
        config: dict[str, Any],
        shape: list[int],
        run_dir: Path,
        total_frames: int,
        device: torch.device,
        worlds: Worlds | None,
    ):
        t = settings.train
        self.settings, self.config, self.shape, self.device, self.worlds = (
            settings,
            config,
            shape,
            device,
            worlds,
        )
        self.run_dir, self.total_frames = run_dir, total_frames
        self.ckpt_dir = run_dir / "checkpoints"
        self.last_path = self.ckpt_dir / "last.pt"
        self.progress = _Progress()
        # Create the algorithm (networks, loss, optimizer, buffer). The periodic greedy evaluation runs
        # eval.py's episode runner on a fixed set of worlds (seed + eval_seed_offset) and scores it with
        # eval.py's metrics, so best.pt is chosen by what eval.py reports.
        self.evaluator = EvaluationSet(
            settings.world, t.eval_episodes, settings.seed + t.eval_seed_offset, device, worlds=worlds
        )
        self.algo = build_algorithm(settings, shape, action_spec(device), device)
        self.save_replay = t.save_replay_buffer and hasattr(
            self.algo, "replay_state"
        )  # DQN's buffer in last.pt
        self.greedy = LearnedPolicy(self.algo.greedy(), settings.algo.name)  # argmax actions, as eval.py's
        # after an imitation warm start the first PPO batches train the critic only (a resumed run too)
        self.warmup_batches = settings.imitation.critic_warmup_batches if t.imitation is not None else 0
        self.collector: Any = None
        self.tracker = EpisodeTracker()
        self.run_log: RunLogger | None = None

    def start(self, resume: dict[str, Any] | None, plan: Any, init: dict[str, Any] | None = None) -> None:
        """Restore a checkpoint (if resuming), open the logger, warm-start (a fresh run with
        ``train.imitation``, or the networks of ``init``, the ``train.init_from`` checkpoint), create the
        collector."""
        s, t, device = self.settings, self.settings.train, self.device
        env_seed = s.seed
        exact = False  # continue the stored episodes in flight (the checkpoint's run state)
        if resume is not None:
            p, algo = self.progress, self.algo
            algo.load_state_dict(resume)
            p.frames, p.batches = int(resume["frames"]), int(resume.get("batches", 0))
            p.best = resume.get("best_eval_success")
            if "replay_buffer" in resume:
                algo.load_replay_state(resume["replay_buffer"])
            why_not = run_state.why_not_exact(resume, s)
            exact = why_not is None
            if not exact:  # fresh worlds, reproducible from the checkpoint's RNG state
                log.warning(
                    "resuming from %s with fresh training worlds, not exactly: %s", plan.path, why_not
                )
                run_state.restore_rng(resume["rng"], device)
                env_seed = int(torch.randint(2**31 - 1, (1,)))
            log.info(
                "resumed from %s at frame %d%s", plan.path, p.frames, " in place" if plan.in_place else ""
            )
        # continue this run dir's event stream and best.pt; train.resume=auto with no last.pt yet also
        # continues (from frame 0) the logs of a start that died before its first checkpoint, so no step
        # appears twice
        in_place = plan.in_place if resume is not None else plan.auto and has_logs(self.run_dir)
        self.run_log = RunLogger(
            self.run_dir, s.logger, self.total_frames, self.progress.frames, t.progress, t.log_every, in_place
        )
        self.run_log.log_config(self.config, ("eval/success_rate", "train/success_rate"))
        # a resumed run restores its own checkpoint (train() reads no init_from for it)
        self.warm_start = resume is None and (t.imitation is not None or init is not None)
        if init is not None:
            if not self.algo.load_weights(init):  # a fresh critic catches up first, as after imitation
                self.warmup_batches = s.imitation.critic_warmup_batches
            log.info("starting from the networks of %s", t.init_from)
        elif self.warm_start:
            # Imitation warm start: clone the expert into the actor (its own worlds, seed + 20000)
            tick = time.perf_counter()
            run_log = self.run_log
            imitation.warm_start(
                self.algo.actor_net, t.imitation, s.imitation, s.world, s.seed, device,
                log_fn=lambda values, r: run_log.scalars(values, r),
            )  # fmt: skip
            run_log.scalars({"time/imitation_seconds": time.perf_counter() - tick}, 0)
        # Create the collector (training worlds seeded `seed`, eval worlds `seed + eval_seed_offset`)
        frames_left = self.total_frames - self.progress.frames
        net = self.algo.networks[0]
        transforms = net.env_transforms() if isinstance(net, RecurrentNetworks) else None
        self.collector = _make_collector(
            s, self.algo.policy, env_seed, device, self.worlds, frames_left, transforms, self.run_dir
        )
        if exact:  # the stored episodes in flight, then the RNG state of the moment the checkpoint was taken
            run_state.restore(resume, self.collector, self.tracker)
            run_state.restore_rng(resume["rng"], device)

    def payload(self, last: bool = False) -> dict[str, Any]:
        """The checkpoint (:func:`hybridnav.checkpoint.build_payload`); ``last``: last.pt, which also
        holds the replay buffer with ``train.save_replay_buffer`` (best.pt never does)."""
        p = self.progress
        return build_payload(
            algo=self.settings.algo.name,
            learner_state=self.algo.state_dict(),
            config=self.config,
            frames=p.frames,
            batches=p.batches,
            best_eval_success=p.best,
            run_state=run_state.capture(self.collector, self.tracker),
            obs_shape=self.shape,
            device=self.device,
            replay_buffer=self.algo.replay_state() if last and self.save_replay else None,
        )

    def evaluate(self) -> None:
        """The greedy evaluation on the fixed eval worlds: its scalars, one episode's picture, and best.pt
        of *this* run dir (a resumed run writes its own at its first evaluation, then whenever the best
        over the whole run, the checkpoint's included, improves)."""
        p, t, run_log = self.progress, self.settings.train, self.run_log
        with full_precision(self.algo.networks):  # in float32, as eval.py's, at any train.precision
            run = self.evaluator.run(self.greedy, record=1 if t.eval_image else 0)
        m = run.metrics()
        p.last_eval = m["success_rate"]
        run_log.scalars(
            {
                "eval/success_rate": m["success_rate"],
                "eval/collision_rate": m["collision_rate"],
                "eval/episode_reward": m["average_reward"],
                "eval/episode_length": m["average_steps"],
            },
            p.frames,
        )
        if run.traces:  # the first episode, drawn as eval.py's renders draw it
            run_log.image("eval/episode", render_episode_image(run.traces[0]), p.frames)
        if p.best is None or p.last_eval > p.best or not (self.ckpt_dir / "best.pt").exists():
            p.best = p.last_eval if p.best is None else max(p.best, p.last_eval)
            save_checkpoint(self.ckpt_dir / "best.pt", self.payload())

    def loop(self, stop: StopRequest) -> str | None:
        """Batches until the frame budget is spent or a stop signal arrives (its name is returned)."""
        p, t = self.progress, self.settings.train
        # the schedules of the uninterrupted run: the first multiple of the period after the current frame
        next_eval = (p.frames // t.eval_every + 1) * t.eval_every if t.eval_every else None
        next_ckpt = (p.frames // t.checkpoint_every + 1) * t.checkpoint_every if t.checkpoint_every else None
        if self.warm_start:
            self.evaluate()  # the warm-started policy, at frame 0
        tick = time.perf_counter()
        iterator = iter(self.collector)
        while p.frames < self.total_frames:
            logs = self._update(next(iterator), tick)
            self.run_log.scalars(logs, p.frames)
            if next_eval is not None and p.frames >= next_eval and p.frames < self.total_frames:
                next_eval += t.eval_every * math.ceil((p.frames - next_eval + 1) / t.eval_every)
                self.evaluate()
            if next_ckpt is not None and p.frames >= next_ckpt:
                next_ckpt += t.checkpoint_every * math.ceil((p.frames - next_ckpt + 1) / t.checkpoint_every)
                self.run_log.flush()  # every point up to the checkpoint's frame is on disk before it
                save_checkpoint(self.last_path, self.payload(last=True))
            self.run_log.progress(p.frames, logs["train/fps"], self.tracker.recent_success, p.last_eval)
            if stop:
                return stop.signal_name
            tick = time.perf_counter()
        return None

    def _update(self, batch: Any, tick: float) -> dict[str, float]:
        """One collected batch: episode stats, the algorithm's update, the frame counters; its logs."""
        p, algo = self.progress, self.algo
        t_collected = time.perf_counter()
        n = batch.numel()
        logs = self.tracker.update(batch)
        algo.on_batch(n)
        algo.set_progress(p.frames / self.total_frames)
        try:
            # after a warm start the critic catches up first
            logs.update(algo.update(batch, train_actor=p.batches >= self.warmup_batches))
        except DivergedError as err:
            kept = (
                f"last good checkpoint: {self.last_path}" if self.last_path.exists() else "no checkpoint yet"
            )
            raise DivergedError(f"training diverged at frame {p.frames}: {err}; {kept}") from err
        if self.settings.train.collector == "multi":
            self.collector.update_policy_weights_()
        p.frames += n
        p.batches += 1
        now = time.perf_counter()
        logs["train/fps"] = n / (now - tick)
        logs["time/collect_fps"] = n / max(t_collected - tick, 1e-9)
        logs["time/update_fps"] = n / max(now - t_collected, 1e-9)
        return logs

    def close(self) -> None:
        if self.collector is not None:
            self.collector.shutdown()
        self.evaluator.close()
        if self.run_log is not None:
            self.run_log.close()
