"""The state a run's next batch depends on beyond the learner (networks, optimizer) and the global RNG:
captured into a checkpoint (``"run_state"``) and restored from it, so that a run stopped at a batch
boundary and resumed continues exactly as the uninterrupted run would have.

With ``train.collector=single`` that is the training env's episodes in flight, its generator and its
world pool (:meth:`hybridnav.env.GridNavEnv.run_state`), the collector's carried step (the last
observations and flags, which the next batch starts from) and the running episode statistics
(:class:`~hybridnav.training.episode_stats.EpisodeTracker`). With ``train.collector=multi`` or
``distributed`` the envs live in the worker processes, out of reach: the checkpoint stores no run state,
and a resumed run plays fresh worlds (reproducibly, from the stored RNG state).

Everything is tensors, numbers, strings and plain containers: a checkpoint stays loadable with
``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from hybridnav.config import ALGORITHMS
from hybridnav.training.config import RunSettings
from hybridnav.training.episode_stats import EpisodeTracker

VERSION = 1
#: ``train.*`` keys the stored run state is tied to: the shape of the env batch and of each batch.
SHAPE_KEYS = ("num_envs", "frames_per_batch", "collector")


def capture(collector: Any, tracker: EpisodeTracker) -> dict[str, Any] | None:
    """The run state of a single-process collector's run (None for a multi-process collector)."""
    if not isinstance(collector, Collector):
        return None
    carrier = collector._carrier  # torchrl keeps the step the next batch starts from here (no public API)
    return {
        "version": VERSION,
        "env": collector.env.run_state(),
        "carrier": carrier.detach().cpu().clone().to_dict(),  # nested plain dicts of tensors
        "tracker": tracker.state_dict(),
    }


def why_not_exact(payload: dict[str, Any], settings: RunSettings) -> str | None:
    """Why ``payload`` (a checkpoint) cannot continue exactly under ``settings``; None when it can."""
    if "run_state" not in payload:
        return "it carries no run state (it predates them)"
    if payload["run_state"] is None:
        return "it was written by a run with train.collector=multi or distributed, whose envs are not stored"
    stored = payload["config"].get("train", {})
    now = settings.train
    changed = [f"train.{k}={stored.get(k)!r} (now {getattr(now, k)!r})" for k in SHAPE_KEYS
               if stored.get(k) != getattr(now, k)]  # fmt: skip
    if changed:
        return "the stored in-flight episodes do not fit this run: " + ", ".join(changed)
    if ALGORITHMS[payload["algo"]].family == "dqn" and "replay_buffer" not in payload:
        return "its DQN replay buffer is not stored (train.save_replay_buffer=false); it refills"
    if int(payload["run_state"].get("version", 0)) != VERSION:
        return f"its run state has version {payload['run_state'].get('version')}, this code reads {VERSION}"
    return None


def restore(payload: dict[str, Any], collector: Collector, tracker: EpisodeTracker) -> None:
    """Put the collector's env, its carried step and ``tracker`` back where ``payload`` left them (after
    :func:`why_not_exact` found nothing in the way). The global RNG state is the caller's to restore,
    after this and everything else that draws from it."""
    state = payload["run_state"]
    env = collector.env
    env.load_run_state(state["env"])
    collector._carrier = TensorDict(state["carrier"], batch_size=env.batch_size, device=env.device)
    tracker.load_state_dict(state["tracker"], env.device)


def restore_rng(rng: dict[str, Any], device: torch.device) -> None:
    """The global torch (and CUDA) generator states of a checkpoint's ``"rng"``."""
    torch.set_rng_state(rng["torch"])
    if device.type == "cuda" and rng.get("cuda"):
        torch.cuda.set_rng_state_all(rng["cuda"])
