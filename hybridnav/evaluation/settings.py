"""Validated settings of ``conf/eval.yaml``: the ``eval`` node, the ``policy`` group, ``checkpoint``.

Their dataclasses (:class:`~hybridnav.config.EvalSettings`, :class:`~hybridnav.config.PolicySettings`) are
part of the config tree's schema in :mod:`hybridnav.config` (keys and types, enforced by Hydra while composing
and again by :func:`~hybridnav.config.typed`). :func:`eval_settings` adds the ranges and cross-field rules
before any work starts; a bad value raises ``ValueError`` naming the dotted key and the value.
:func:`merge_env_config` builds the env part of the config for a learned policy: the env config stored in the
checkpoint, with whatever the command line overrode.
"""

from __future__ import annotations

import copy
from typing import Any

from omegaconf import OmegaConf

from hybridnav.config import (
    EvalSettings,
    PolicySettings,
    check_at_least,
    check_choice,
    check_device,
    config_node,
    fail,
    typed,
)
from hybridnav.models.symmetry import GROUPS
from hybridnav.resources import is_pretrained_name, pretrained_path
from hybridnav.rollout.policies import LEARNED, POLICIES

ENV_GROUPS = ("map", "env", "guidance", "reward", "fov")
ACTIONS = ("greedy", "sample")  #: choices of ``eval.actions``
SAMPLED = ("ppo",)  #: policies with an action distribution to sample from

__all__ = ["EvalSettings", "PolicySettings", "eval_settings", "merge_env_config", "overridden_env_keys"]


def eval_settings(cfg: Any) -> tuple[EvalSettings, PolicySettings, str | None]:
    """Validate ``eval``, ``policy`` and ``checkpoint`` of the composed config.

    ``checkpoint`` is a file path, or the name of a shipped model (a value without a folder or a
    suffix, e.g. ``hybrid``: :func:`hybridnav.resources.pretrained_path`), returned as its file's path.

    Returns:
        (eval settings, policy settings, checkpoint path or None).

    Raises:
        ValueError: naming the dotted key and the bad value.
    """
    ev = typed(EvalSettings, "eval", config_node(cfg, "eval"))
    pol = typed(PolicySettings, "policy", config_node(cfg, "policy"))
    check_at_least("eval.episodes", ev.episodes, 1)
    check_at_least("eval.num_envs", ev.num_envs, 1)
    check_at_least("eval.pool_size", ev.pool_size, 1)
    check_at_least("eval.render", ev.render, 0)
    if ev.render > ev.episodes:
        fail("eval.render", f"<= eval.episodes ({ev.episodes})", ev.render)
    if not ev.fps > 0:
        fail("eval.fps", "a number > 0", ev.fps)
    check_at_least("eval.trail", ev.trail, 0)
    check_at_least("eval.max_frames", ev.max_frames, 2)
    check_at_least("eval.cell_px", ev.cell_px, 1, allow_none=True)
    check_at_least("eval.escape_after", ev.escape_after, 1, allow_none=True)
    check_at_least("eval.escape_steps", ev.escape_steps, 1)
    check_at_least("eval.escape_cycle", ev.escape_cycle, 2, allow_none=True)
    check_device("eval.device", ev.device)
    check_choice("policy.name", pol.name, POLICIES)
    if ev.symmetry is not None:
        check_choice("eval.symmetry", ev.symmetry, GROUPS)
        if pol.name not in LEARNED:
            raise ValueError(
                f"config key 'eval.symmetry' is {ev.symmetry!r} but policy={pol.name}: it averages a learned "
                f"policy's scores over views, and a classical policy has none; leave it unset"
            )
    check_choice("eval.actions", ev.actions, ACTIONS)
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
        fail("checkpoint", "a file path or a pretrained model's name", checkpoint)
    if checkpoint in ("", "???"):
        checkpoint = None
    if pol.name in LEARNED and checkpoint is None:
        raise ValueError(
            f"policy={pol.name} needs a trained model: pass checkpoint=PATH or the name of a shipped "
            f"model, e.g. checkpoint=hybrid (config key 'checkpoint' is unset)"
        )
    if pol.name not in LEARNED and checkpoint is not None:
        raise ValueError(
            f"config key 'checkpoint' is set ({checkpoint!r}) but policy={pol.name} does not use one; "
            f"use policy=ppo or policy=dqn"
        )
    if checkpoint is not None and is_pretrained_name(checkpoint):
        try:
            checkpoint = str(pretrained_path(checkpoint))
        except ValueError as err:
            raise ValueError(f"config key 'checkpoint': {err} (or give a file path)") from err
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
        node = OmegaConf.create(copy.deepcopy(stored[g]))
        given = OmegaConf.create(composed.get(g, {}))
        for group, key in keys:
            if group == g:
                OmegaConf.update(node, key, OmegaConf.select(given, key, throw_on_missing=True), merge=False)
        out[g] = OmegaConf.to_container(node)
    return out
