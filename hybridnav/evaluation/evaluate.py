"""``eval.py``'s logic: config -> policy -> episodes -> metrics -> files.

:func:`evaluate` validates everything first (eval settings, the checkpoint, the env config, the map's
free area), then runs ``eval.episodes`` episodes and writes, in ``output_dir``:

* ``eval.json``: the metrics of :func:`hybridnav.rollout.metrics.summarize` (with the outcome
  breakdown ``outcomes``) plus ``policy``, ``checkpoint``, ``actions`` (``greedy`` or ``sample`` for
  a learned policy, null for a classical one) and the resolved ``config`` the episodes ran under;
* ``episodes.csv``: one row per episode (:data:`hybridnav.rollout.metrics.CSV_COLUMNS`), its
  ``outcome`` class among them;
* ``renders/episode_XXXX.gif`` and ``.png`` for the first ``eval.render`` episodes.

Every file is written atomically (a temporary file in the same directory, then ``os.replace``): a
reader never sees half a file, and an interrupted run leaves the previous file intact. A checkpoint
is read from disk once.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs.utils import ExplorationType
from tqdm import tqdm

from hybridnav.checkpoint import INPUT_KEYS, config_differences, load_checkpoint, network_from_checkpoint
from hybridnav.config import ALGORITHMS, WorldSettings, obs_shape, world_settings
from hybridnav.env.grid_env import GridNavEnv
from hybridnav.evaluation.settings import EvalSettings, PolicySettings, eval_settings, merge_env_config
from hybridnav.files import write_atomic
from hybridnav.models import action_spec, greedy_policy, ppo_actor, uses_action_mask
from hybridnav.models.recurrent import RecurrentNetworks
from hybridnav.models.symmetry import SymmetricScores
from hybridnav.rendering import EpisodeTrace, save_episode
from hybridnav.rollout.escape import FrozenEscape
from hybridnav.rollout.metrics import EpisodeRecord, format_table, summarize, write_episodes_csv
from hybridnav.rollout.policies import (
    LEARNED,
    AStarFollower,
    AStarReplan,
    FieldReplanPolicy,
    FovReplanPolicy,
    GoalReplanPolicy,
    LearnedPolicy,
    Policy,
    RandomPolicy,
    ReactivePolicy,
)
from hybridnav.rollout.runner import RunResult, run_episodes


def load_learned_policy(
    path: str, name: str, device: str, actions: str = "greedy", symmetry: str | None = None
) -> tuple[LearnedPolicy, dict[str, Any]]:
    """Load a checkpoint for ``policy=ppo`` / ``policy=dqn``: (policy, checkpoint dict).

    With ``actions="greedy"`` the policy takes the argmax of the network's scores (over the allowed
    actions if the checkpoint was trained with an action mask); with ``"sample"`` (PPO only) it is the
    PPO actor run under ``ExplorationType.RANDOM``, drawing each action from the (masked, likewise)
    categorical over the logits, with torch's global RNG. With ``symmetry`` (``eval.symmetry``: ``flips``
    or ``dihedral``) the network's scores are averaged over the mirrored and turned views of each
    observation first (:class:`~hybridnav.models.symmetry.SymmetricScores`). The file is read once.

    Raises:
        FileNotFoundError: the file does not exist (names key ``checkpoint`` and the path).
        ValueError: the file is truncated or not a hybridnav checkpoint, its model does not match
            its config, or it was trained with an algorithm that ``name`` does not run; ``symmetry``
            with a recurrent model (its state would mix the views).
    """
    ckpt = load_checkpoint(path, key="checkpoint")
    try:
        family = ALGORITHMS[ckpt["algo"]].family  # the learned policy that runs it (load_checkpoint checked)
        if family != name:
            raise ValueError(f"{path} holds a '{ckpt['algo']}' model but policy={name}; use policy={family}")
        net = network_from_checkpoint(ckpt, path).to(device).eval()
        masked = uses_action_mask(ckpt["config"].get("env") or {})
        if symmetry is not None:
            if isinstance(net, RecurrentNetworks):
                raise ValueError(
                    f"{path} holds a recurrent model, and eval.symmetry={symmetry} needs a feed-forward one "
                    f"(the recurrent state would mix the views); leave eval.symmetry unset"
                )
            net = SymmetricScores(net, symmetry).to(device)
    except ValueError as err:  # the messages name the file and what is wrong with it
        raise ValueError(f"config key 'checkpoint': {err}") from err
    if actions == "sample":
        actor = ppo_actor(net, action_spec(device), masked)
        return LearnedPolicy(actor, name, ExplorationType.RANDOM), ckpt
    return LearnedPolicy(greedy_policy(net, masked), name), ckpt


def with_escape(policy: Policy, ev: EvalSettings) -> Policy:
    """``policy`` wrapped in the frozen-obstacle escape when ``eval.escape_after`` or ``eval.escape_cycle``
    is set."""
    if ev.escape_after is None and ev.escape_cycle is None:
        return policy
    return FrozenEscape(policy, ev.escape_after, ev.escape_steps, ev.escape_cycle)


def build_policy(name: str, seed: int, device: str) -> Policy:
    """A classical policy by name (one of :data:`hybridnav.evaluation.policies.CLASSICAL`)."""
    if name == "astar":
        return AStarFollower()
    if name == "astar_replan":
        return AStarReplan()
    if name == "reactive":
        return ReactivePolicy()
    if name == "fov_replan":
        return FovReplanPolicy()
    if name == "goal_replan":
        return GoalReplanPolicy()
    if name == "field_replan":
        return FieldReplanPolicy()
    if name == "random":
        return RandomPolicy(seed, device=device)
    raise ValueError(f"config key 'policy.name': no classical policy named {name!r}")


def _plain(cfg: Any) -> dict[str, Any]:
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return dict(cfg)


def _chunks(episodes: int, pool_size: int) -> list[int]:
    size = min(episodes, pool_size)
    out = [size] * (episodes // size)
    if episodes % size:
        out.append(episodes % size)
    return out


def evaluate(
    cfg: Any,
    output_dir: str | Path,
    overrides: Sequence[str] = (),
    *,
    echo: bool = True,
) -> dict[str, Any]:
    """Evaluate the configured policy; write ``eval.json``, ``episodes.csv`` and renders.

    Torch's global RNG is seeded with ``eval.seed`` before the policy is loaded and the episodes run
    (inside ``torch.random.fork_rng``, so the caller's RNG state is left as it was): with
    ``eval.actions=sample`` the same ``eval.seed`` and ``eval.num_envs`` give the same episodes.

    Args:
        cfg: the composed ``conf/eval.yaml`` (DictConfig or plain dict).
        output_dir: where to write (Hydra's run dir from ``eval.py``).
        overrides: Hydra's task overrides; for learned policies they decide which env groups
            replace the ones stored in the checkpoint.
        echo: print the metrics table.

    Returns:
        The content of ``eval.json``.
    """
    started = time.perf_counter()
    composed = _plain(cfg)
    ev, pol, checkpoint = eval_settings(composed)
    device = torch.device(ev.device)
    with torch.random.fork_rng(devices=[device.index or 0] if device.type == "cuda" else []):
        torch.manual_seed(ev.seed)  # sampled actions (eval.actions=sample) draw from torch's global RNG
        return _evaluate(composed, ev, pol, checkpoint, output_dir, list(overrides), echo, started)


def _evaluate(
    composed: dict[str, Any],
    ev: EvalSettings,
    pol: PolicySettings,
    checkpoint: str | None,
    output_dir: str | Path,
    overrides: list[str],
    echo: bool,
    started: float,
) -> dict[str, Any]:
    """:func:`evaluate` after the eval settings are validated and torch's RNG is seeded: the policy and
    the config the episodes run under, the episodes, the files."""
    policy, ckpt, resolved = _policy_and_config(composed, ev, pol, checkpoint, overrides)
    settings = _episode_settings(resolved, ev, checkpoint, ckpt)
    records, traces, seconds = _run_pools(settings, policy, ev, pol.name)
    metrics = summarize(records, seconds)
    if isinstance(policy, FrozenEscape):  # the episodes the escape drove in, and those that collided
        escaped = [r for r in records if r.escape_steps > 0]
        metrics["escape_episodes"] = len(escaped)
        metrics["escape_episodes_collided"] = sum(r.collision for r in escaped)
        metrics["escape_collisions"] = sum(r.escape_collision for r in escaped)  # on an escape's step
    result: dict[str, Any] = {
        "policy": pol.name,
        "checkpoint": checkpoint,
        "actions": ev.actions if pol.name in LEARNED else None,
        "trained": None
        if ckpt is None
        else {"algo": ckpt["algo"], "frames": ckpt.get("frames"), "seed": ckpt["config"].get("seed")},
        **metrics,
        "wall_seconds": time.perf_counter() - started,
        "command": "python eval.py " + " ".join(overrides) if overrides else None,
        "config": resolved,
    }
    out_dir = Path(output_dir)
    _write_outputs(out_dir, result, records, traces, ev)
    if echo:
        where = (
            settings.map.path
            if settings.map.kind == "movingai"
            else f"{settings.map.kind} {settings.map.height}x{settings.map.width}"
        )
        name = pol.name if result["actions"] is None else f"{pol.name} ({ev.actions})"
        title = f"policy={name}  map={where}  env={settings.env.name}  -> {out_dir}"
        print(format_table(metrics, title=title))
    return result


def _policy_and_config(
    composed: dict[str, Any],
    ev: EvalSettings,
    pol: PolicySettings,
    checkpoint: str | None,
    overrides: list[str],
) -> tuple[Policy, dict[str, Any] | None, dict[str, Any]]:
    """The policy, the checkpoint payload (learned policies) and the config the episodes run under: for a
    learned policy the checkpoint's env config with the command line's groups and keys on top, checked
    against what the model was trained with."""
    if pol.name not in LEARNED:
        return with_escape(build_policy(pol.name, ev.seed, ev.device), ev), None, composed
    policy, ckpt = load_learned_policy(checkpoint, pol.name, ev.device, ev.actions, ev.symmetry)  # type: ignore[arg-type]
    policy = with_escape(policy, ev)
    stored = ckpt["config"]
    train_seed = stored.get("seed")
    if train_seed is not None and train_seed == ev.seed:
        raise ValueError(
            f"config key 'eval.seed' ({ev.seed}) equals the training seed of {checkpoint}; "
            f"evaluate on worlds the model has not trained on"
        )
    resolved = merge_env_config(composed, stored, overrides)
    # What the model's inputs mean must match training (checkpoint.INPUT_KEYS).
    mismatch = config_differences(stored, resolved, keys=INPUT_KEYS)
    if mismatch:
        key, then, now = mismatch[0]
        raise ValueError(
            f"config key '{key}' is {now!r} but {checkpoint} was trained with {key}={then!r}: "
            f"the model's inputs would not mean what it learnt; evaluate it with {key}={then}"
        )
    return policy, ckpt, resolved


def _episode_settings(
    resolved: dict[str, Any], ev: EvalSettings, checkpoint: str | None, ckpt: dict[str, Any] | None
) -> WorldSettings:
    """What the episodes really run under: one pass over never-seen worlds, seeded ``eval.seed``
    (``resolved`` is updated to say so, as ``eval.json`` records it)."""
    resolved["seed"] = ev.seed
    resolved["map"] = {
        **resolved.get("map", {}),
        "pool_size": min(ev.episodes, ev.pool_size),
        "pool_reuse": 1,
        "prefetch": False,  # each env plays exactly one pool; nothing to generate ahead
    }
    settings = world_settings(resolved)
    if ckpt is not None and tuple(ckpt["obs_shape"]) != obs_shape(settings):
        raise ValueError(
            f"config key 'checkpoint': {checkpoint} expects observations of shape "
            f"{tuple(ckpt['obs_shape'])}, but fov.size={settings.fov.size}, "
            f"fov.stack={settings.fov.stack} give {obs_shape(settings)}"
        )
    return settings


def _run_pools(
    settings: WorldSettings, policy: Policy, ev: EvalSettings, name: str
) -> tuple[list[EpisodeRecord], list[EpisodeTrace], float]:
    """``eval.episodes`` episodes in pools of at most ``eval.pool_size`` worlds, pool ``c`` seeded
    ``eval.seed + c``: the records and traces in episode order and the policy's decision seconds."""
    records: list[EpisodeRecord] = []
    traces: list[EpisodeTrace] = []
    seconds = 0.0
    bar = tqdm(total=ev.episodes, desc=f"eval {name}", unit="ep", disable=not ev.progress, leave=False)
    first = 0
    for c, size in enumerate(_chunks(ev.episodes, ev.pool_size)):
        seed = ev.seed + c
        chunk = dataclasses.replace(
            settings, map=dataclasses.replace(settings.map, pool_size=size, pool_reuse=1), seed=seed
        )
        env = GridNavEnv(chunk, num_envs=min(ev.num_envs, size), device=ev.device)
        res: RunResult = run_episodes(
            env, policy, size, first_episode=first, seed=seed, record=ev.render, progress=bar
        )
        records += res.records
        traces += res.traces
        seconds += res.policy_seconds
        first += size
        env.close()
    bar.close()
    return records, traces, seconds


def _write_outputs(
    out_dir: Path,
    result: dict[str, Any],
    records: list[EpisodeRecord],
    traces: list[EpisodeTrace],
    ev: EvalSettings,
) -> None:
    """``episodes.csv``, ``eval.json`` and the renders of the first ``eval.render`` episodes."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "episodes.csv", lambda tmp: write_episodes_csv(records, tmp))
    write_atomic(out_dir / "eval.json", lambda tmp: tmp.write_text(json.dumps(result, indent=2)))
    if not traces:
        return
    render_dir = out_dir / "renders"
    render_dir.mkdir(exist_ok=True)
    for episode, trace in enumerate(traces):  # traces are episodes 0 .. eval.render - 1
        stem = render_dir / f"episode_{episode:04d}"
        save_episode(
            trace,
            stem.with_suffix(".gif"),
            stem.with_suffix(".png"),
            fps=ev.fps,
            trail=ev.trail,
            cell_px=ev.cell_px,
            max_frames=ev.max_frames,
        )


__all__ = ["EvalSettings", "build_policy", "evaluate", "load_learned_policy", "with_escape"]
