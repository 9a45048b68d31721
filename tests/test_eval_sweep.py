"""Density sweeps with eval.py: job folders named by the swept keys only, and report's sweep mode."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from hybridnav.evaluation.report import load_results, swept_key
from hybridnav.evaluation.report import main as report_main
from hybridnav.training.sweep import swept_keys

from conftest import run_app


def test_swept_keys_are_the_sweep_overrides_of_the_command_line_and_the_sweeper_params():
    task = ["policy=astar", "env.dynamic_density=0.01,0.02", "map.height=10", "eval.seed=range(1,3)"]
    assert swept_keys(task) == {"env.dynamic_density", "eval.seed"}
    assert swept_keys(["policy=ppo", "checkpoint=models/hybrid.pt"]) == set()
    assert swept_keys(["map=random"], {"map.static_density": "0.1,0.3", "eval.episodes": "5"}) == {
        "map.static_density"
    }


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """A real multirun of eval.py (its app in this process): two policies x two densities on 10 x 10 maps,
    6 episodes each."""
    out = tmp_path_factory.mktemp("sweep") / "density"
    proc = run_app(
        "eval.py",
        "-m",
        "policy=astar,astar_replan",
        "env.dynamic_density=0.02,0.08",
        "map.height=10",
        "map.width=10",
        "eval.episodes=6",
        "eval.progress=false",
        f"hydra.sweep.dir={out}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_multirun_job_folders_carry_only_the_swept_keys(sweep):
    names = sorted(p.parent.name for p in sweep.rglob("eval.json"))
    assert names == [
        "0_env.dynamic_density=0.02,policy=astar",
        "1_env.dynamic_density=0.08,policy=astar",
        "2_env.dynamic_density=0.02,policy=astar_replan",
        "3_env.dynamic_density=0.08,policy=astar_replan",
    ]
    job = json.loads((sweep / "3_env.dynamic_density=0.08,policy=astar_replan" / "eval.json").read_text())
    assert job["policy"] == "astar_replan" and job["config"]["env"]["dynamic_density"] == 0.08
    assert job["config"]["map"]["height"] == 10 and job["episodes"] == 6


def test_report_sweep_mode_draws_success_against_the_swept_key_per_policy(sweep, tmp_path):
    assert swept_key(load_results([sweep])) == "env.dynamic_density"
    report_main([str(sweep), "--sweep", "--out", str(tmp_path / "sweep")])
    success, collisions, episodes = (tmp_path / "sweep.md").read_text().strip().split("\n\n")
    rows = success.splitlines()
    assert rows[0] == "| env.dynamic_density | astar success | astar_replan success |"
    assert [r.split(" | ")[0] for r in rows[2:]] == ["| 0.02", "| 0.08"]
    by_file = {(r["policy"], r["config"]["env"]["dynamic_density"]): r for r in load_results([sweep])}
    lo, hi = by_file[("astar_replan", 0.08)]["success_rate_ci95"]
    rate = by_file[("astar_replan", 0.08)]["success_rate"]
    assert f"{100 * rate:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]" in rows[3].split(" | ")[2]
    assert "collisions" in collisions.splitlines()[0] and episodes == "Episodes per cell: 6."
    with Image.open(tmp_path / "sweep.png") as png:
        assert png.format == "PNG" and png.size[0] > 300


def test_report_sweep_mode_names_the_keys_when_it_cannot_tell_which_one_is_swept(sweep, tmp_path):
    with pytest.raises(ValueError, match="env.dynamic_density, map.height"):
        bad = json.loads(next(sweep.rglob("eval.json")).read_text())
        bad["config"]["map"]["height"] = 12
        (tmp_path / "x").mkdir()
        (tmp_path / "x" / "eval.json").write_text(json.dumps(bad))
        report_main([str(sweep), str(tmp_path / "x"), "--sweep", "--out", str(tmp_path / "s")])
