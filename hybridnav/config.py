"""Typed, validated settings for the environment side of the config tree.

The YAML files under ``conf/`` are composed by Hydra; :func:`env_settings` turns the composed root
config into frozen dataclasses, checking every value first. A bad value raises ``ValueError`` naming
the dotted key and the value, before any map is generated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

MAP_KINDS = ("random", "movingai")
#: ``env.action_mask``: none (the paper), static (static cells and the map edge), shield (also cells a
#: visible moving obstacle could be on after the step).
ACTION_MASKS = ("none", "static", "shield")


@dataclass(frozen=True)
class MapSettings:
    """``map`` group: which static map a world is built on and how worlds are pooled."""

    kind: str = "random"  #: ``random`` (a new random map per world) or ``movingai`` (a fixed file)
    height: int = 50  #: rows H (random maps; read from the file for movingai)
    width: int = 50  #: columns W
    static_density: float = 0.2  #: fraction of cells blocked on random maps, in [0, 1)
    path: str | None = None  #: MovingAI ``.map`` file (``map=movingai``)
    pool_size: int = 1024  #: worlds generated ahead of time, in one batch
    pool_reuse: int = 1  #: episodes per world before the pool is regenerated (1: a new world each)
    prefetch: bool = True  #: generate the next pool in a background thread


@dataclass(frozen=True)
class EnvSettings:
    """``env`` group: moving obstacles, collisions and the step limit."""

    name: str = "dynamic"  #: ``dynamic`` or ``static`` (informational)
    dynamic_density: float = 0.01  #: moving obstacles = round(density * H * W), in [0, 1)
    p_wait: float = 0.9  #: probability that a blocked obstacle waits rather than reverses
    collision_ends_episode: bool = True  #: a collision terminates the episode as a failure
    max_steps: int | None = None  #: truncation limit; None means H * W
    action_mask: str = "none"  #: ``"action_mask"`` output: ``none``, ``static`` or ``shield``


@dataclass(frozen=True)
class GuidanceSettings:
    """``guidance`` group: the two halves of the A* guidance, switchable separately."""

    name: str = "on"
    observe: bool = True  #: show the local path segment P_l in the observation
    reward: bool = True  #: pay the r2 / r1 + N_e * r3 guidance terms of Eq. 1
    #: re-anchor the guidance at the robot: show the shortest static path from its current cell (descent
    #: on the goal's distance field) and pay r2 for each new minimum distance to the goal (needs the
    #: guidance on: observe or reward)
    replan: bool = False


@dataclass(frozen=True)
class RewardSettings:
    """``reward`` group: the constants of Eq. 1."""

    r1: float = -1.0  #: every step that does not advance along the guidance
    r2: float = 10.0  #: a step onto the next guidance cell
    r3: float = 4.0  #: per guidance cell advanced when rejoining the path
    r_collision: float = -100.0  #: static obstacle, map edge or moving obstacle
    r_terminal: float = 100.0  #: reaching the goal


@dataclass(frozen=True)
class FovSettings:
    """``fov`` group: the local field of view."""

    size: int = 15  #: H_l = W_l, odd and >= 3
    stack: int = 3  #: N_t, frames of history stacked in the observation
    moving_value: float = -1.0  #: view-channel value of a moving obstacle (0 free and 1 static are fixed)


@dataclass(frozen=True)
class WorldSettings:
    """Everything the environment needs, validated."""

    map: MapSettings
    env: EnvSettings
    guidance: GuidanceSettings
    reward: RewardSettings
    fov: FovSettings
    seed: int = 0


def config_node(cfg: Any, name: str) -> dict:
    """The node ``name`` of a composed config as a plain dict ({} when absent)."""
    node = cfg.get(name) if cfg is not None else None
    if node is None:
        return {}
    if isinstance(node, DictConfig):
        node = OmegaConf.to_container(node, resolve=True)
    if not isinstance(node, dict):
        raise ValueError(f"config key '{name}' must be a mapping, got {node!r}")
    return node


def build_section(cls: type, name: str, node: dict) -> Any:
    """``cls(**node)``, rejecting keys ``cls`` does not declare with the dotted key named."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(node) - known)
    if unknown:
        raise ValueError(f"unknown config key '{name}.{unknown[0]}' (known: {sorted(known)})")
    return cls(**node)


def _section(cfg: Any, name: str, cls: type) -> Any:
    return build_section(cls, name, config_node(cfg, name))


def _check_type(key: str, value: Any, kind: type | tuple[type, ...], allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return
    if isinstance(value, bool) and kind is not bool:
        raise ValueError(f"config key '{key}' must be {getattr(kind, '__name__', kind)}, got {value!r}")
    if not isinstance(value, kind):
        raise ValueError(f"config key '{key}' must be {getattr(kind, '__name__', kind)}, got {value!r}")


def env_settings(cfg: Any) -> WorldSettings:
    """Validate the composed root config and return typed settings.

    Raises:
        ValueError: naming the dotted key and the bad value.
        FileNotFoundError: when ``map.path`` does not exist.
    """
    m = _section(cfg, "map", MapSettings)
    e = _section(cfg, "env", EnvSettings)
    g = _section(cfg, "guidance", GuidanceSettings)
    r = _section(cfg, "reward", RewardSettings)
    f = _section(cfg, "fov", FovSettings)
    seed = cfg.get("seed", 0) if cfg is not None else 0

    _check_type("map.prefetch", m.prefetch, bool)
    if m.kind not in MAP_KINDS:
        raise ValueError(f"config key 'map.kind' must be one of {MAP_KINDS}, got {m.kind!r}")
    for key in ("pool_size", "pool_reuse"):
        v = getattr(m, key)
        _check_type(f"map.{key}", v, int)
        if v < 1:
            raise ValueError(f"config key 'map.{key}' must be >= 1, got {v!r}")
    if m.kind == "random":
        for key in ("height", "width"):
            v = getattr(m, key)
            _check_type(f"map.{key}", v, int)
            if v < 2:
                raise ValueError(f"config key 'map.{key}' must be >= 2, got {v!r}")
        _check_type("map.static_density", m.static_density, float)
        if not 0.0 <= m.static_density < 1.0:
            raise ValueError(f"config key 'map.static_density' must be in [0, 1), got {m.static_density!r}")
    else:
        if m.path in (None, "", "???"):
            raise ValueError("config key 'map.path' must name a MovingAI .map file for map=movingai")
        if not Path(m.path).is_file():
            raise FileNotFoundError(f"config key 'map.path': map file not found: {m.path}")

    _check_type("env.dynamic_density", e.dynamic_density, float)
    if not 0.0 <= e.dynamic_density < 1.0:
        raise ValueError(f"config key 'env.dynamic_density' must be in [0, 1), got {e.dynamic_density!r}")
    _check_type("env.p_wait", e.p_wait, float)
    if not 0.0 <= e.p_wait <= 1.0:
        raise ValueError(f"config key 'env.p_wait' must be in [0, 1], got {e.p_wait!r}")
    _check_type("env.collision_ends_episode", e.collision_ends_episode, bool)
    _check_type("env.max_steps", e.max_steps, int, allow_none=True)
    if e.max_steps is not None and e.max_steps < 1:
        raise ValueError(f"config key 'env.max_steps' must be >= 1 (or null for H*W), got {e.max_steps!r}")
    if e.action_mask not in ACTION_MASKS:
        raise ValueError(f"config key 'env.action_mask' must be one of {ACTION_MASKS}, got {e.action_mask!r}")

    _check_type("guidance.observe", g.observe, bool)
    _check_type("guidance.reward", g.reward, bool)
    _check_type("guidance.replan", g.replan, bool)
    if g.replan and not (g.observe or g.reward):
        raise ValueError(
            "config key 'guidance.replan' is true but the guidance is off (guidance.observe and "
            "guidance.reward are false): there is no guidance to re-anchor; use guidance=on or replan=false"
        )
    for key in ("r1", "r2", "r3", "r_collision", "r_terminal"):
        v = getattr(r, key)
        _check_type(f"reward.{key}", v, float)
        if not math.isfinite(v):
            raise ValueError(f"config key 'reward.{key}' must be finite, got {v!r}")

    _check_type("fov.size", f.size, int)
    if f.size < 3 or f.size % 2 == 0:
        raise ValueError(f"config key 'fov.size' must be odd and >= 3, got {f.size!r}")
    _check_type("fov.moving_value", f.moving_value, float)
    if not math.isfinite(f.moving_value) or f.moving_value in (0.0, 1.0):
        raise ValueError(
            f"config key 'fov.moving_value' must be finite and differ from free (0) and static (1), "
            f"got {f.moving_value!r}"
        )
    _check_type("fov.stack", f.stack, int)
    if f.stack < 1:
        raise ValueError(f"config key 'fov.stack' must be >= 1, got {f.stack!r}")
    _check_type("seed", seed, int)
    return WorldSettings(map=m, env=e, guidance=g, reward=r, fov=f, seed=int(seed))
