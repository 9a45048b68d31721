"""Typed, validated settings of ``conf/eval.yaml``: the ``eval`` node, the ``policy`` group, ``checkpoint``.

:func:`eval_settings` checks every value before any work starts; a bad value raises ``ValueError``
naming the dotted key and the value. :func:`merge_env_config` builds the env part of the config for a
learned policy: the env config stored in the checkpoint, with whatever the command line overrode.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

from hybridnav.config import build_section, config_node
from hybridnav.evaluation.policies import LEARNED, POLICIES

ENV_GROUPS = ("map", "env", "guidance", "reward", "fov")
ACTIONS = ("greedy", "sample")  #: choices of ``eval.actions``
SAMPLED = ("ppo",)  #: policies with an action distribution to sample from


@dataclass(frozen=True)
class EvalSettings:
    """``eval`` node."""

    episodes: int = 500  #: episodes to run (one world each), >= 1
    seed: int = 12345  #: seed of the evaluation worlds; keep it apart from training seeds
    num_envs: int = 32  #: envs stepped together (capped at the episode count)
    pool_size: int = 500  #: worlds generated at once; more episodes run in pools seeded seed, seed+1, ...
    render: int = 0  #: write GIF + final-frame PNG of the first ``render`` episodes (0 = none)
    fps: float = 8.0  #: frames per second of the GIFs
    trail: int = 3  #: cells of each moving obstacle's past drawn as a fading trail
    max_frames: int = 300  #: longer episodes are subsampled to this many GIF frames
    cell_px: int | None = None  #: pixels per cell in pictures; null = fit the map into ~560 px
    progress: bool = True  #: show a tqdm progress bar
    device: str = "cpu"  #: torch device for the env and the policy
    #: learned policies: ``greedy`` (argmax) or ``sample`` (draw from the actor's distribution,
    #: torch's RNG seeded from ``seed``); classical policies take ``greedy`` only
    actions: str = "greedy"


@dataclass(frozen=True)
class PolicySettings:
    """``policy`` group."""

    name: str = "astar"  #: one of astar, astar_replan, random, ppo, dqn


def _int(key: str, value: Any, low: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"config key '{key}' must be an integer, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"config key '{key}' must be >= {low}, got {value!r}")


def eval_settings(cfg: Any) -> tuple[EvalSettings, PolicySettings, str | None]:
    """Validate ``eval``, ``policy`` and ``checkpoint`` of the composed config.

    Returns:
        (eval settings, policy settings, checkpoint path or None).

    Raises:
        ValueError: naming the dotted key and the bad value.
    """
    ev = build_section(EvalSettings, "eval", config_node(cfg, "eval"))
    pol = build_section(PolicySettings, "policy", config_node(cfg, "policy"))
    _int("eval.episodes", ev.episodes, 1)
    _int("eval.seed", ev.seed)
    _int("eval.num_envs", ev.num_envs, 1)
    _int("eval.pool_size", ev.pool_size, 1)
    _int("eval.render", ev.render, 0)
    if ev.render > ev.episodes:
        raise ValueError(
            f"config key 'eval.render' must be <= eval.episodes ({ev.episodes}), got {ev.render!r}"
        )
    if isinstance(ev.fps, bool) or not isinstance(ev.fps, int | float) or ev.fps <= 0:
        raise ValueError(f"config key 'eval.fps' must be a number > 0, got {ev.fps!r}")
    _int("eval.trail", ev.trail, 0)
    _int("eval.max_frames", ev.max_frames, 2)
    if ev.cell_px is not None:
        _int("eval.cell_px", ev.cell_px, 1)
    if not isinstance(ev.progress, bool):
        raise ValueError(f"config key 'eval.progress' must be true or false, got {ev.progress!r}")
    if not isinstance(ev.device, str):
        raise ValueError(f"config key 'eval.device' must be a device string, got {ev.device!r}")
    if pol.name not in POLICIES:
        raise ValueError(f"config key 'policy.name' must be one of {POLICIES}, got {pol.name!r}")
    if ev.actions not in ACTIONS:
        raise ValueError(f"config key 'eval.actions' must be one of {ACTIONS}, got {ev.actions!r}")
    if ev.actions == "sample" and pol.name not in SAMPLED:
        why = (
            "a classical policy has no action distribution"
            if pol.name not in LEARNED
            else "a DQN policy is greedy in its Q-values and has no action distribution"
        )
        raise ValueError(
            f"config key 'eval.actions' is 'sample' but policy={pol.name}: {why}; "
            f"use eval.actions=greedy (sampling needs policy={'/'.join(SAMPLED)})"
        )
    checkpoint = cfg.get("checkpoint") if cfg is not None else None
    if checkpoint is not None and not isinstance(checkpoint, str):
        raise ValueError(f"config key 'checkpoint' must be a file path, got {checkpoint!r}")
    if checkpoint in ("", "???"):
        checkpoint = None
    if pol.name in LEARNED and checkpoint is None:
        raise ValueError(
            f"policy={pol.name} needs a trained model: pass checkpoint=PATH "
            f"(config key 'checkpoint' is unset)"
        )
    if pol.name not in LEARNED and checkpoint is not None:
        raise ValueError(
            f"config key 'checkpoint' is set ({checkpoint!r}) but policy={pol.name} does not use one; "
            f"use policy=ppo or policy=dqn"
        )
    return ev, pol, checkpoint


def overridden_env_keys(overrides: list[str]) -> tuple[set[str], set[tuple[str, str]]]:
    """Parse Hydra task overrides into (groups selected, (group, key) pairs set) for the env groups.

    ``map=movingai`` selects a whole group; ``map.height=32`` or ``+env.max_steps=99`` sets one key.
    """
    groups: set[str] = set()
    keys: set[tuple[str, str]] = set()
    for item in overrides:
        lhs = item.split("=", 1)[0].lstrip("+~")
        head, _, rest = lhs.partition(".")
        if head not in ENV_GROUPS:
            continue
        if rest:
            keys.add((head, rest))
        else:
            groups.add(head)
    return groups, keys


def merge_env_config(composed: dict, stored: dict, overrides: list[str]) -> dict:
    """The env groups for a learned policy: the checkpoint's, replaced where the command line says so.

    Args:
        composed: the composed eval config (plain dict).
        stored: the resolved config stored in the checkpoint (plain dict).
        overrides: Hydra's task overrides (``HydraConfig.get().overrides.task``).

    Returns:
        A copy of ``composed`` whose env groups come from ``stored`` except the overridden ones: a
        group selection (``map=movingai``) takes the whole composed group, a key override
        (``map.height=32``) takes that key's composed value.
    """
    out = copy.deepcopy(composed)
    groups, keys = overridden_env_keys(overrides)
    for g in ENV_GROUPS:
        if g in groups or g not in stored:
            continue
        node = copy.deepcopy(stored[g])
        for group, key in keys:
            if group == g:
                _set_dotted(node, key, _get_dotted(composed.get(g, {}), key))
        out[g] = node
    return out


def _get_dotted(node: dict, key: str) -> Any:
    for part in key.split("."):
        node = node[part]
    return node


def _set_dotted(node: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
