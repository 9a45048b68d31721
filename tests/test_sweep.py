"""``train.py -m hydra/sweeper=ppo_optuna``: real Optuna trials through Hydra on train.py's returned score
(train.py's app in this process)."""

from __future__ import annotations

import pytest
import yaml

from hybridnav.checkpoint import load_checkpoint

from conftest import TINY_RUN, run_app

# Two batches on a 10x10 map per trial, one greedy evaluation at the end: a few seconds a trial.
TINY = [
    *TINY_RUN,
    "train.total_frames=256",
    "train.frames_per_batch=128",
    "train.eval_every=0",
    "train.eval_episodes=4",
    "train.eval_image=false",
    "train.checkpoint_every=0",
    "algo.minibatch_size=64",
]
SPACE = {"algo.lr": (1.0e-5, 1.0e-3), "algo.entropy_coef": (1.0e-4, 5.0e-2), "algo.gamma": (0.95, 0.999)}


def test_optuna_sweeper_runs_two_trials_and_reports_the_best_returned_score(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
    sweep = tmp_path / "sweep"
    app = run_app(
        "train.py",
        "-m",
        "hydra/sweeper=ppo_optuna",
        "hydra.sweeper.n_trials=2",
        *TINY,
        f"hydra.sweep.dir={sweep}",
    )
    assert app.returncode == 0, f"sweep failed:\n{app.stdout[-3000:]}\n{app.stderr[-3000:]}"
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and (p / ".hydra").is_dir())
    assert len(jobs) == 2
    scores, trials = [], []
    for job in jobs:
        ckpt = load_checkpoint(job / "checkpoints" / "last.pt")
        algo = ckpt["config"]["algo"]
        params = {key: algo[key.split(".")[1]] for key in SPACE}
        for key, (low, high) in SPACE.items():
            assert low <= params[key] <= high, (key, params[key])
        trials.append(params)
        scores.append(ckpt["best_eval_success"])
    assert trials[0] != trials[1]  # the sampler drew two points of the search space
    results = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert results["name"] == "optuna"
    assert set(results["best_params"]) == set(SPACE)
    assert results["best_value"] == pytest.approx(max(scores))  # maximised: the returned eval success
    best_job = scores.index(max(scores))
    for key in SPACE:
        assert results["best_params"][key] == pytest.approx(trials[best_job][key])
