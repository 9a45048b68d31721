"""eval.py end to end through the real Hydra CLI, the report, real maps, and every bad-input case."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from PIL import Image

from hybridnav.evaluation import evaluate
from hybridnav.evaluation.report import main as report_main
from hybridnav.evaluation.settings import merge_env_config
from hybridnav.rollout.metrics import read_episodes_csv

from conftest import compose_eval, run_app

ROOT = Path(__file__).resolve().parents[1]
TINY_MAP = ("map.height=10", "map.width=10")


def run_cli(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, script, *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


@pytest.fixture
def checkpoint(tiny_run) -> Path:
    """The session's tiny PPO checkpoint (three batches on 10 x 10 maps, trained in process; train.py's own
    contract is tested in test_train.py). Read only."""
    return tiny_run / "checkpoints" / "last.pt"


def test_cli_evaluates_a_trained_checkpoint_on_another_map_size(checkpoint, tmp_path):
    out = tmp_path / "eval"
    proc = run_cli(
        "eval.py",
        "policy=ppo",
        f"checkpoint={checkpoint}",
        "map.height=12",
        "map.width=14",
        "eval.episodes=6",
        "eval.render=1",
        f"hydra.run.dir={out}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "success_rate" in proc.stdout and "ms_per_step" in proc.stdout and "timeout_stuck" in proc.stdout
    result = json.loads((out / "eval.json").read_text())
    assert result["policy"] == "ppo" and result["episodes"] == 6 and result["actions"] == "greedy"
    assert sum(o["count"] for o in result["outcomes"].values()) == 6
    assert result["trained"]["algo"] == "ppo" and result["trained"]["frames"] == 768
    cfg = result["config"]
    # The overridden keys win; the rest of the env config is the checkpoint's.
    assert (cfg["map"]["height"], cfg["map"]["width"]) == (12, 14)
    assert cfg["map"]["pool_reuse"] == 1 and cfg["seed"] == 12345
    assert len(read_episodes_csv(out / "episodes.csv")) == 6
    with Image.open(out / "renders" / "episode_0000.gif") as gif:
        assert gif.n_frames >= 2


def test_cli_multirun_compares_policies_on_the_same_episodes_and_reports(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run_app(
        "eval.py",
        "-m",
        "policy=astar,astar_replan,random",
        *TINY_MAP,
        "env.dynamic_density=0.05",
        "eval.episodes=10",
        "eval.progress=false",
        f"hydra.sweep.dir={sweep}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = sorted(sweep.rglob("eval.json"))
    # Only the varied key names a job folder (not map.height, env.dynamic_density, eval.episodes).
    assert [p.parent.name for p in results] == ["0_policy=astar", "1_policy=astar_replan", "2_policy=random"]
    episodes = [
        [(r.episode, r.seed, r.world, r.optimal_length) for r in read_episodes_csv(p.parent / "episodes.csv")]
        for p in results
    ]
    assert episodes[0] == episodes[1] == episodes[2]
    by_policy = {json.loads(p.read_text())["policy"]: json.loads(p.read_text()) for p in results}
    assert by_policy["astar_replan"]["collision_rate"] == 0.0

    report_main([str(sweep), "--out", str(tmp_path / "cmp"), "--title", "test"])
    metrics_table, breakdown = (tmp_path / "cmp.md").read_text().split("\n\n")
    table = metrics_table.splitlines()
    assert len(table) == 2 + 3 and "astar_replan" in table[3]
    rows = breakdown.splitlines()
    assert len(rows) == 2 + 3 and "collision_moving_entered" in rows[0] and "astar_replan" in rows[3]
    with Image.open(tmp_path / "cmp.png") as png:
        assert png.format == "PNG" and png.size[0] > 300


def test_cli_bad_input_exits_with_a_clear_message(tmp_path):
    proc = run_app("eval.py", "policy=ppo", f"hydra.run.dir={tmp_path / 'x'}")
    assert proc.returncode == 2
    assert "checkpoint=PATH" in proc.stderr and "policy=ppo" in proc.stderr
    # a file that is not a checkpoint, from the real command: one line naming it, no traceback, no
    # weights_only=False advice
    proc = run_cli("eval.py", "policy=ppo", "checkpoint=README.md", f"hydra.run.dir={tmp_path / 'y'}")
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith("error: config key 'checkpoint'") and "README.md" in lines[-1]
    assert "Traceback" not in proc.stderr and "weights_only=False" not in proc.stderr


@pytest.mark.parametrize(
    "args, line",
    [
        (
            ("policy=greedy",),
            "error: unknown option policy=greedy (config group 'policy' has: astar, astar_replan, dqn, "
            "field_replan, fov_replan, goal_replan, ppo, random, reactive)",
        ),
        (("eval.episodes=many",), "error: config key 'eval.episodes' must be an integer, got 'many'"),
    ],
    ids=["unknown-policy", "wrong-type"],
)
def test_cli_config_that_does_not_compose_is_one_line_and_exit_2(tmp_path, args, line):
    proc = run_app("eval.py", *args, f"hydra.run.dir={tmp_path / 'x'}")
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert [x for x in proc.stderr.splitlines() if x.strip()] == [line]
    assert not (tmp_path / "x").exists()


def test_movingai_map(tmp_path):
    path = ROOT / "data" / "movingai" / "maze-32-32-2.map"
    cfg = compose_eval("policy=astar_replan", "map=movingai", f"map.path={path}", "eval.episodes=4")
    result = evaluate(cfg, tmp_path, echo=False)
    assert result["config"]["map"]["path"] == str(path)
    # the replanner never collides with what it sees; on this maze it gets through or waits (98 / 100
    # successes in results/movingai; here 3 of these 4 episodes, the fourth a timeout)
    assert result["collision_rate"] == 0.0 and result["successes"] >= 3
    assert result["successes"] + result["timeouts"] == 4
    rows = read_episodes_csv(tmp_path / "episodes.csv")
    assert all(r.optimal_length >= r.manhattan for r in rows)


# ---------------------------------------------------------------- bad input, before any work
def _truncated(checkpoint: Path, tmp: Path) -> Path:
    data = checkpoint.read_bytes()
    out = tmp / "truncated.pt"
    out.write_bytes(data[: len(data) // 2])
    return out


def _not_a_checkpoint(checkpoint: Path, tmp: Path) -> Path:
    out = tmp / "weights.pt"
    torch.save({"weights": torch.zeros(3)}, out)
    return out


def _copy(checkpoint: Path, tmp: Path) -> Path:
    out = tmp / "model.pt"
    shutil.copy(checkpoint, out)
    return out


@pytest.mark.parametrize(
    "make, overrides, error, match",
    [
        (_truncated, ("policy=ppo",), ValueError, r"'checkpoint'.*truncated\.pt"),
        (_not_a_checkpoint, ("policy=ppo",), ValueError, r"'checkpoint'.*weights\.pt.*missing"),
        (_copy, ("policy=dqn",), ValueError, r"model\.pt holds a 'ppo' model but policy=dqn"),
        (_copy, ("policy=ppo", "fov.size=7"), ValueError, r"model\.pt expects observations.*fov\.size=7"),
        (_copy, ("policy=astar",), ValueError, r"'checkpoint' is set"),
        (_copy, ("policy=ppo", "fov.moving_value=-1.0"), ValueError, r"'fov\.moving_value' is -1\.0.*=2\.0"),
        (_copy, ("policy=ppo", "guidance.replan=true"), ValueError, r"'guidance\.replan' is True.*=False"),
    ],
    ids=[
        "truncated",
        "not-a-checkpoint",
        "wrong-algo",
        "wrong-fov",
        "checkpoint-for-astar",
        "other-moving-value",
        "other-guidance-reading",
    ],
)
def test_bad_checkpoints(checkpoint, tmp_path, make, overrides, error, match):
    path = make(checkpoint, tmp_path)
    cfg = compose_eval(*overrides, f"checkpoint={path}", *TINY_MAP)
    out = tmp_path / "out"
    with pytest.raises(error, match=match):
        evaluate(cfg, out, overrides=list(overrides), echo=False)
    assert not out.exists()


def test_the_eval_seed_must_differ_from_the_training_seed(checkpoint, tmp_path):
    cfg = compose_eval("policy=ppo", f"checkpoint={checkpoint}", "eval.seed=0")
    with pytest.raises(ValueError, match="eval.seed"):
        evaluate(cfg, tmp_path / "out", echo=False)


def _tiny_movingai(tmp: Path) -> str:
    path = tmp / "tiny.map"
    path.write_text("type octile\nheight 3\nwidth 4\nmap\n@@@@\n@..@\n@@.@\n")
    return str(path)


@pytest.mark.parametrize(
    "overrides, error, match",
    [
        (("eval.episodes=0",), ValueError, r"'eval\.episodes' must be >= 1, got 0"),
        (("eval.render=5", "eval.episodes=2"), ValueError, r"'eval\.render' must be <= eval\.episodes"),
        (("policy=ppo",), ValueError, r"policy=ppo needs a trained model: pass checkpoint=PATH"),
        (
            ("policy=dqn", "checkpoint=/no/such/model.pt"),
            FileNotFoundError,
            r"'checkpoint'.*/no/such/model\.pt",
        ),
        (("map.static_density=0.95", "map.height=4", "map.width=4"), ValueError, r"map 4x4 has 1 free cells"),
        (
            ("map=movingai", "map.path=TINY", "env.dynamic_density=0.2"),
            ValueError,
            r"tiny\.map has 3 free cells",
        ),
        (("map=movingai", "map.path=/no/such.map"), FileNotFoundError, r"'map\.path'.*/no/such\.map"),
        (("+eval.episode=3",), ValueError, r"unknown config key 'eval\.episode'"),
        (("policy.name=greedy",), ValueError, r"'policy\.name' must be one of"),
        (("eval.device=tpu",), ValueError, r"'eval\.device' must be 'cpu' or 'cuda\[:N\]', got 'tpu'"),
        (
            ("eval.actions=argmax",),
            ValueError,
            r"'eval\.actions' must be one of \('greedy', 'sample'\), got 'argmax'",
        ),
        (("eval.actions=sample",), ValueError, r"'eval\.actions' is 'sample' but policy=astar: a classical"),
        (
            ("policy=dqn", "checkpoint=/no/such/model.pt", "eval.actions=sample"),
            ValueError,
            r"'eval\.actions' is 'sample' but policy=dqn",
        ),
    ],
    ids=[
        "no-episodes",
        "render-too-many",
        "ppo-without-checkpoint",
        "missing-checkpoint",
        "random-map-too-full",
        "movingai-map-too-small",
        "missing-map",
        "typo-key",
        "unknown-policy",
        "unknown-device",
        "unknown-actions",
        "sample-classical",
        "sample-dqn",
    ],
)
def test_bad_input(tmp_path, overrides, error, match):
    overrides = tuple(o.replace("TINY", _tiny_movingai(tmp_path)) for o in overrides)
    cfg = compose_eval(*overrides)
    out = tmp_path / "out"
    with pytest.raises(error, match=match):
        evaluate(cfg, out, echo=False)
    assert not out.exists()


def test_learned_policy_runs_on_the_checkpoint_env_unless_overridden(checkpoint, tmp_path):
    base = ("policy=ppo", f"checkpoint={checkpoint}", "eval.episodes=2")
    result = evaluate(compose_eval(*base), tmp_path / "a", overrides=list(base), echo=False)
    assert (result["config"]["map"]["height"], result["config"]["map"]["width"]) == (10, 10)  # as trained
    over = (*base, "env=static")
    result = evaluate(compose_eval(*over), tmp_path / "b", overrides=list(over), echo=False)
    assert result["config"]["env"]["name"] == "static"
    assert result["config"]["map"]["height"] == 10


def test_merge_env_config_group_selection_and_key_overrides():
    composed = {"map": {"kind": "movingai", "path": "m.map", "height": None}, "env": {"p_wait": 0.5, "x": 1}}
    stored = {"map": {"kind": "random", "height": 10}, "env": {"p_wait": 0.9, "x": 2}, "fov": {"size": 15}}
    cli = ["map=movingai", "map.path=m.map", "env.p_wait=0.5", "seed=3"]
    merged = merge_env_config(composed, stored, cli)
    assert merged["map"] == composed["map"]  # group selected on the command line: the composed group
    assert merged["env"] == {"p_wait": 0.5, "x": 2}  # one key overridden, the rest as trained
    assert merged["fov"] == {"size": 15}


@pytest.mark.parametrize("actions", ["greedy", "sample"])
def test_a_checkpoint_is_read_once(checkpoint, tmp_path, monkeypatch, actions):
    reads = []
    load = torch.load

    def counting_load(f, *args, **kwargs):
        reads.append(f)
        return load(f, *args, **kwargs)

    monkeypatch.setattr(torch, "load", counting_load)
    overrides = ["policy=ppo", f"checkpoint={checkpoint}", "eval.episodes=2", f"eval.actions={actions}"]
    evaluate(compose_eval(*overrides), tmp_path, overrides=overrides, echo=False)
    assert len(reads) == 1, reads


def test_outputs_are_written_atomically(tmp_path, monkeypatch):
    """eval.json, episodes.csv and every render reach their names by os.replace of a finished temporary
    file in the same directory (a reader never sees half a file); no temporary file is left."""
    replaced = []
    replace = os.replace

    def recording_replace(src, dst, *args, **kwargs):
        assert Path(src).parent == Path(dst).parent and Path(src).stat().st_size > 0
        replaced.append(Path(dst))
        return replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", recording_replace)
    cfg = compose_eval("policy=astar", *TINY_MAP, "eval.episodes=3", "eval.render=2")
    evaluate(cfg, tmp_path, echo=False)
    renders = [tmp_path / "renders" / f"episode_{i:04d}{ext}" for i in range(2) for ext in (".gif", ".png")]
    assert sorted(replaced) == sorted([tmp_path / "eval.json", tmp_path / "episodes.csv", *renders])
    assert json.loads((tmp_path / "eval.json").read_text())["episodes"] == 3
    assert len(read_episodes_csv(tmp_path / "episodes.csv")) == 3
    for path in renders:
        with Image.open(path) as img:
            assert img.format == path.suffix[1:].upper()
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
