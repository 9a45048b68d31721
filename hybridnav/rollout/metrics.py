"""Episode records and the evaluation metrics (the paper's, section IV.C, and G2RL's).

Definitions, over the N evaluated episodes (the README's "Evaluation" section repeats them):

* ``success_rate``: episodes that reached the goal / N (Eq. 2, "goal reached maps / total maps").
* ``collision_rate``: episodes with at least one collision / N (with ``env.collision_ends_episode``
  a collision ends the episode, so success, collision and timeout partition the episodes).
* ``timeout_rate``: episodes cut by the step limit (truncated) / N.
* ``outcomes``: for each class of :data:`hybridnav.rollout.outcomes.OUTCOMES` (success, the kind
  of the first collision, or the kind of timeout; one class per episode, see that module), its
  ``count``, ``rate`` = count / N and the rate's ``ci95``. The classes partition the episodes; with
  ``env.collision_ends_episode`` the collision classes sum to ``collision_rate`` and the timeout
  classes to ``timeout_rate``. ``outcome_params`` records the constants of the "stuck" test.
* ``average_reward``: mean undiscounted return per episode.
* ``moving_cost``: mean over successful episodes of steps / Manhattan(start, goal) (G2RL).
* ``detour_percentage``: mean over successful episodes of (steps - optimal) / optimal x 100, optimal
  being the length of the static shortest path, the guidance P_g (G2RL). ``detour_percentage_median``:
  their median (one episode with a short optimal path can move the mean by tens of points).
* ``ms_per_step``: policy decision wall time per robot step, in milliseconds (a batched policy's
  call is shared equally over the envs it decided for).

Rates come with 95 % Wilson score intervals; means with a normal-approximation 95 % interval.
Metrics over successful episodes are ``None`` when no episode succeeded.
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from hybridnav.rollout.outcomes import (
    COLLISION_OUTCOMES,
    OUTCOMES,
    STUCK_MAX_CELLS,
    STUCK_WINDOW,
    TIMEOUT_OUTCOMES,
)

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


@dataclass(frozen=True)
class EpisodeRecord:
    """One evaluated episode (a row of ``episodes.csv``)."""

    episode: int  #: index in the evaluation set, the same for every policy
    seed: int  #: seed of the world pool the episode's world was drawn from
    world: int  #: index of the world in that pool
    success: bool  #: reached the goal
    collision: bool  #: collided at least once
    timeout: bool  #: cut by the step limit
    outcome: str  #: why it ended, one of :data:`~hybridnav.rollout.outcomes.OUTCOMES`
    steps: int  #: robot steps taken
    optimal_length: int  #: moves on the static shortest path (the guidance), L
    manhattan: int  #: |start - goal|_1
    ret: float  #: undiscounted return (column ``return`` in the CSV)
    escape_steps: int = 0  #: steps the frozen-obstacle escape drove (``eval.escape_after``; else 0)
    escape_collision: bool = False  #: the first collision came on a step the escape drove

    def __post_init__(self) -> None:
        o = self.outcome
        if o not in OUTCOMES:
            raise ValueError(f"episode {self.episode}: outcome must be one of {OUTCOMES}, got {o!r}")
        consistent = (
            (o == "success") == self.success
            and (o not in COLLISION_OUTCOMES or self.collision)
            and (o not in TIMEOUT_OUTCOMES or (self.timeout and not self.collision))
        )
        if not consistent:
            raise ValueError(
                f"episode {self.episode}: outcome {o!r} contradicts success={self.success}, "
                f"collision={self.collision}, timeout={self.timeout}"
            )

    @property
    def moving_cost(self) -> float:
        return self.steps / self.manhattan

    @property
    def detour_percentage(self) -> float:
        return (self.steps - self.optimal_length) / self.optimal_length * 100.0


CSV_COLUMNS = (
    "episode",
    "seed",
    "world",
    "success",
    "collision",
    "timeout",
    "steps",
    "optimal_length",
    "manhattan",
    "return",
    "moving_cost",
    "detour_percentage",
    "outcome",  # after the first columns, so readers of those by position keep working
    "escape_steps",
    "escape_collision",
)
OPTIONAL_COLUMNS = ("escape_steps", "escape_collision")  #: read as 0 from a file without them


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion ``successes / n``.

    Raises:
        ValueError: when ``n < 1`` or ``successes`` is outside ``[0, n]``.
    """
    if n < 1:
        raise ValueError(f"wilson_interval needs n >= 1 trials, got {n!r}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes!r}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def mean_interval(values: Sequence[float], z: float = Z95) -> tuple[float, float] | None:
    """Normal-approximation interval mean +- z * s / sqrt(n); None for no values, the point for one."""
    n = len(values)
    if n == 0:
        return None
    m = sum(values) / n
    if n == 1:
        return m, m
    var = sum((v - m) ** 2 for v in values) / (n - 1)
    half = z * math.sqrt(var / n)
    return m - half, m + half


def _mean(values: Sequence[float]) -> float | None:
    return sum(values) / len(values) if values else None


def _median(values: Sequence[float]) -> float | None:
    return statistics.median(values) if values else None


def summarize(records: Sequence[EpisodeRecord], policy_seconds: float = 0.0) -> dict[str, Any]:
    """All metrics of a set of episodes, as a JSON-ready dict.

    Args:
        records: the episodes.
        policy_seconds: total wall time spent in the policy's decisions over these episodes.

    Raises:
        ValueError: on an empty ``records``.
    """
    n = len(records)
    if n == 0:
        raise ValueError("summarize needs at least one episode record")
    wins = [r for r in records if r.success]
    n_success = len(wins)
    n_collision = sum(r.collision for r in records)
    n_timeout = sum(r.timeout for r in records)
    n_outcome = {name: sum(r.outcome == name for r in records) for name in OUTCOMES}
    total_steps = sum(r.steps for r in records)
    returns = [r.ret for r in records]
    costs = [r.moving_cost for r in wins]
    detours = [r.detour_percentage for r in wins]
    out: dict[str, Any] = {
        "episodes": n,
        "success_rate": n_success / n,
        "success_rate_ci95": list(wilson_interval(n_success, n)),
        "collision_rate": n_collision / n,
        "collision_rate_ci95": list(wilson_interval(n_collision, n)),
        "timeout_rate": n_timeout / n,
        "timeout_rate_ci95": list(wilson_interval(n_timeout, n)),
        "average_reward": _mean(returns),
        "average_reward_ci95": list(mean_interval(returns)),
        "moving_cost": _mean(costs),
        "moving_cost_ci95": None if not costs else list(mean_interval(costs)),
        "detour_percentage": _mean(detours),
        "detour_percentage_ci95": None if not detours else list(mean_interval(detours)),
        "detour_percentage_median": _median(detours),
        "ms_per_step": policy_seconds * 1000.0 / total_steps if total_steps else 0.0,
        "average_steps": total_steps / n,
        "successes": n_success,
        "collisions": n_collision,
        "timeouts": n_timeout,
        "outcomes": {
            name: {"count": k, "rate": k / n, "ci95": list(wilson_interval(k, n))}
            for name, k in n_outcome.items()
        },
        "outcome_params": {"stuck_window": STUCK_WINDOW, "stuck_max_cells": STUCK_MAX_CELLS},
    }
    return out


def write_episodes_csv(records: Sequence[EpisodeRecord], path: str | Path) -> None:
    """One row per episode, columns :data:`CSV_COLUMNS` (booleans as 0/1; moving_cost and
    detour_percentage blank for unsuccessful episodes)."""
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for r in records:
            row = {f.name: getattr(r, f.name) for f in fields(r)}
            row["return"] = row.pop("ret")
            for key in ("success", "collision", "timeout", "escape_collision"):
                row[key] = int(row[key])
            # G2RL's path metrics are defined for successful episodes only; blank otherwise.
            row["moving_cost"] = f"{r.moving_cost:.6g}" if r.success else ""
            row["detour_percentage"] = f"{r.detour_percentage:.6g}" if r.success else ""
            writer.writerow(row)


def read_episodes_csv(path: str | Path) -> list[EpisodeRecord]:
    """Inverse of :func:`write_episodes_csv`.

    Raises:
        ValueError: the file lacks some of :data:`CSV_COLUMNS` (e.g. one written before ``outcome``);
            :data:`OPTIONAL_COLUMNS` may be missing.
    """
    out = []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or ()) and c not in OPTIONAL_COLUMNS]
        if missing:
            raise ValueError(f"{path} is not an episodes.csv of eval.py: missing columns {missing}")
        for row in reader:
            out.append(
                EpisodeRecord(
                    episode=int(row["episode"]),
                    seed=int(row["seed"]),
                    world=int(row["world"]),
                    success=row["success"] == "1",
                    collision=row["collision"] == "1",
                    timeout=row["timeout"] == "1",
                    outcome=row["outcome"],
                    steps=int(row["steps"]),
                    optimal_length=int(row["optimal_length"]),
                    manhattan=int(row["manhattan"]),
                    ret=float(row["return"]),
                    escape_steps=int(row.get("escape_steps") or 0),
                    escape_collision=row.get("escape_collision") == "1",
                )
            )
    return out


def _fmt(value: Any, pct: bool = False) -> str:
    if value is None:
        return "n/a"
    return f"{100 * value:.1f}%" if pct else f"{value:.3g}" if abs(value) < 1000 else f"{value:.1f}"


def format_table(metrics: dict[str, Any], title: str = "") -> str:
    """A readable plain-text table of :func:`summarize`'s output."""
    rows = []
    for key in ("success_rate", "collision_rate", "timeout_rate"):
        lo, hi = metrics[f"{key}_ci95"]
        rows.append((key, _fmt(metrics[key], pct=True), f"[{_fmt(lo, True)}, {_fmt(hi, True)}]"))
    rows.append(("outcomes", "", ""))
    for name, o in metrics["outcomes"].items():
        lo, hi = o["ci95"]
        rows.append(
            (f"  {name}", _fmt(o["rate"], pct=True), f"[{_fmt(lo, True)}, {_fmt(hi, True)}]  n={o['count']}")
        )
    for key in ("average_reward", "moving_cost", "detour_percentage"):
        ci = metrics.get(f"{key}_ci95")
        rows.append((key, _fmt(metrics[key]), "n/a" if ci is None else f"[{_fmt(ci[0])}, {_fmt(ci[1])}]"))
    rows.append(("detour_percentage_median", _fmt(metrics["detour_percentage_median"]), ""))
    rows.append(("ms_per_step", f"{metrics['ms_per_step']:.3f}", ""))
    rows.append(("average_steps", _fmt(metrics["average_steps"]), ""))
    rows.append(("episodes", str(metrics["episodes"]), ""))
    if "escape_episodes" in metrics:  # eval.escape_after: the episodes the escape drove in
        rows.append(("escape_episodes", str(metrics["escape_episodes"]), ""))
        rows.append(("escape_episodes_collided", str(metrics["escape_episodes_collided"]), ""))
        rows.append(("escape_collisions", str(metrics["escape_collisions"]), ""))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows + [("", "value", "")])
    lines = [title] if title else []
    lines.append(f"{'metric':<{w0}}  {'value':>{w1}}  95% CI")
    lines.append("-" * (w0 + w1 + 20))
    lines += [f"{a:<{w0}}  {b:>{w1}}  {c}" for a, b, c in rows]
    return "\n".join(lines)
