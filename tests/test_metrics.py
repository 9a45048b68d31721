"""Metric definitions on hand-built episode records."""

import math

import pytest

from hybridnav.rollout.metrics import (
    CSV_COLUMNS,
    EpisodeRecord,
    format_table,
    mean_interval,
    read_episodes_csv,
    summarize,
    wilson_interval,
    write_episodes_csv,
)
from hybridnav.rollout.outcomes import OUTCOMES, STUCK_MAX_CELLS, STUCK_WINDOW


def rec(
    episode,
    success=False,
    collision=False,
    timeout=False,
    steps=10,
    optimal=8,
    manhattan=5,
    ret=0.0,
    outcome=None,
    escape_steps=0,
    escape_collision=False,
):
    if outcome is None:
        outcome = "success" if success else "collision_static" if collision else "timeout_wander"
    return EpisodeRecord(
        episode=episode,
        seed=7,
        world=episode,
        success=success,
        collision=collision,
        timeout=timeout,
        outcome=outcome,
        steps=steps,
        optimal_length=optimal,
        manhattan=manhattan,
        ret=ret,
        escape_steps=escape_steps,
        escape_collision=escape_collision,
    )


RECORDS = [
    rec(0, success=True, steps=10, optimal=8, manhattan=5, ret=170.0),  # cost 2.0, detour 25 %
    rec(1, success=True, steps=6, optimal=6, manhattan=6, ret=150.0),  # cost 1.0, detour 0 %
    rec(
        2,
        collision=True,
        steps=3,
        ret=-100.0,
        outcome="collision_moving_entered",
        escape_steps=1,
        escape_collision=True,
    ),
    rec(3, timeout=True, steps=40, ret=-40.0, outcome="timeout_stuck", escape_steps=6),
]


@pytest.mark.parametrize(
    "k, n, lo, hi",
    # Reference values of the 95 % Wilson score interval (z = 1.96).
    [(0, 10, 0.0, 0.2775), (5, 10, 0.2366, 0.7634), (10, 10, 0.7225, 1.0), (1, 4, 0.0456, 0.6994)],
)
def test_wilson_interval_reference_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got[0] == pytest.approx(lo, abs=1e-4)
    assert got[1] == pytest.approx(hi, abs=1e-4)


def test_wilson_interval_contains_the_rate_and_narrows():
    for n in (1, 7, 100):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert wilson_interval(50, 100)[1] - wilson_interval(50, 100)[0] > (
        wilson_interval(500, 1000)[1] - wilson_interval(500, 1000)[0]
    )


@pytest.mark.parametrize("k, n", [(0, 0), (3, 2), (-1, 5)])
def test_wilson_interval_rejects_bad_counts(k, n):
    with pytest.raises(ValueError):
        wilson_interval(k, n)


def test_summarize_rates_rewards_and_success_only_costs():
    m = summarize(RECORDS, policy_seconds=0.059)
    assert m["episodes"] == 4
    assert m["success_rate"] == 0.5
    assert m["collision_rate"] == 0.25
    assert m["timeout_rate"] == 0.25
    assert m["success_rate_ci95"] == pytest.approx(list(wilson_interval(2, 4)))
    assert m["average_reward"] == pytest.approx((170 + 150 - 100 - 40) / 4)
    # Only the two successful episodes count: steps / Manhattan and (steps - optimal) / optimal.
    assert m["moving_cost"] == pytest.approx((10 / 5 + 6 / 6) / 2)
    assert m["detour_percentage"] == pytest.approx((25.0 + 0.0) / 2)
    assert m["detour_percentage_median"] == pytest.approx(12.5)
    # 59 ms over 10 + 6 + 3 + 40 = 59 steps.
    assert m["ms_per_step"] == pytest.approx(1.0)
    assert m["average_steps"] == pytest.approx(59 / 4)
    lo, hi = m["average_reward_ci95"]
    assert lo < m["average_reward"] < hi


def test_summarize_without_successes_has_no_success_only_metrics():
    m = summarize([rec(0, collision=True, ret=-100.0), rec(1, timeout=True, ret=-5.0)])
    assert m["success_rate"] == 0.0
    assert m["moving_cost"] is None and m["detour_percentage"] is None
    assert m["detour_percentage_median"] is None
    assert m["moving_cost_ci95"] is None
    assert "n/a" in format_table(m)


def test_summarize_rejects_no_episodes():
    with pytest.raises(ValueError, match="at least one"):
        summarize([])


def test_mean_interval():
    assert mean_interval([]) is None
    assert mean_interval([3.0]) == (3.0, 3.0)
    lo, hi = mean_interval([1.0, 3.0])
    half = 1.959963984540054 * math.sqrt(2.0 / 2)
    assert (lo, hi) == pytest.approx((2.0 - half, 2.0 + half))


def test_episodes_csv_round_trip(tmp_path):
    path = tmp_path / "episodes.csv"
    write_episodes_csv(RECORDS, path)
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_COLUMNS
    for col in ("episode", "seed", "success", "collision", "outcome", "steps", "optimal_length", "return"):
        assert col in header
    assert read_episodes_csv(path) == RECORDS
    cells = [line.split(",") for line in path.read_text().splitlines()[1:]]
    assert header.index("outcome") == 12  # the columns before it keep their positions
    assert [c[12] for c in cells] == [r.outcome for r in RECORDS]
    assert [int(c[header.index("escape_steps")]) for c in cells] == [r.escape_steps for r in RECORDS]
    assert [c[header.index("escape_collision")] for c in cells] == ["0", "0", "1", "0"]


def test_episodes_csv_without_outcomes_is_rejected(tmp_path):
    path = tmp_path / "old.csv"
    write_episodes_csv(RECORDS, path)
    lines = [",".join(line.split(",")[:12]) for line in path.read_text().splitlines()]  # up to outcome
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"missing columns \['outcome'\]"):
        read_episodes_csv(path)


def test_summarize_outcome_breakdown_counts_rates_and_intervals():
    records = RECORDS + [
        rec(4, collision=True, outcome="collision_moving_entered"),
        rec(5, timeout=True, outcome="timeout_lost"),
    ]
    m = summarize(records)
    assert list(m["outcomes"]) == list(OUTCOMES)
    counts = {k: v["count"] for k, v in m["outcomes"].items()}
    assert counts == {
        "success": 2,
        "collision_static": 0,
        "collision_moving_entered": 2,
        "collision_moving_stayed": 0,
        "collision_moving_swap": 0,
        "timeout_lost": 1,
        "timeout_stuck": 1,
        "timeout_wander": 0,
    }
    entered = m["outcomes"]["collision_moving_entered"]
    assert entered["rate"] == pytest.approx(2 / 6)
    assert entered["ci95"] == pytest.approx(list(wilson_interval(2, 6)))
    assert m["outcomes"]["collision_static"]["ci95"] == pytest.approx(list(wilson_interval(0, 6)))
    # The classes partition the episodes; collision and timeout classes add up to those rates.
    assert sum(v["rate"] for v in m["outcomes"].values()) == pytest.approx(1.0)
    assert m["outcomes"]["success"]["rate"] == m["success_rate"]
    assert sum(v["count"] for k, v in m["outcomes"].items() if k.startswith("collision")) == m["collisions"]
    assert sum(v["count"] for k, v in m["outcomes"].items() if k.startswith("timeout")) == m["timeouts"]
    assert m["outcome_params"] == {"stuck_window": STUCK_WINDOW, "stuck_max_cells": STUCK_MAX_CELLS}


@pytest.mark.parametrize(
    "flags, outcome, match",
    [
        ({"success": True}, "timeout_lost", "contradicts"),
        ({"collision": True}, "success", "contradicts"),
        ({"timeout": True}, "collision_static", "contradicts"),
        ({"timeout": True, "collision": True}, "timeout_stuck", "contradicts"),
        ({"timeout": True}, "lost", "must be one of"),
    ],
)
def test_episode_record_rejects_an_outcome_its_flags_contradict(flags, outcome, match):
    with pytest.raises(ValueError, match=match):
        rec(9, outcome=outcome, **flags)


def test_format_table_lists_every_metric():
    table = format_table(summarize(RECORDS, 0.01), title="policy=x")
    for key in ("success_rate", "collision_rate", "timeout_rate", "average_reward", "moving_cost", *OUTCOMES):
        assert key in table
    assert "50.0%" in table and "policy=x" in table
    entered = next(line for line in table.splitlines() if "collision_moving_entered" in line)
    assert "25.0%" in entered and "n=1" in entered
