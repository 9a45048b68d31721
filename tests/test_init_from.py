"""``train.init_from``: a fresh run that starts from another checkpoint's networks (fine-tuning), with a
fresh optimizer and its own frame count; checkpoints whose networks do not fit are refused before work."""

from __future__ import annotations

import shutil

import pytest
import torch

from hybridnav.checkpoint import load_checkpoint

from conftest import PPO_TINY, TINY_TRAIN, compose_cfg, run_app, small_train


def _max_diff(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].float() - b[k].float()).abs().max()) for k in a)


def test_a_run_starts_from_the_checkpoint_s_networks_with_a_fresh_optimizer(tiny_run, tmp_path):
    start = load_checkpoint(tiny_run / "checkpoints" / "last.pt")
    # a near-zero learning rate: what the run ends with is what it started from
    frozen = ("algo.lr=1e-12", "algo.anneal_lr=false", "train.total_frames=256", *PPO_TINY)
    init = f"train.init_from={tiny_run / 'checkpoints' / 'last.pt'}"
    # the maps may change (here 12 x 12 instead of 10 x 10); only the networks have to fit
    result = small_train(tmp_path / "tuned", *frozen, init, "map.height=12", "map.width=12")
    tuned = load_checkpoint(result.checkpoint)
    assert result.frames == 256 and tuned["frames"] == 256  # its own frame count, not the start's + 256
    assert _max_diff(tuned["model"], start["model"]) < 1e-6
    assert _max_diff(tuned["critic"], start["critic"]) < 1e-6
    # a fresh optimizer: Adam's step count is this run's updates only
    steps = {int(s["step"]) for s in tuned["optimizer"]["state"].values()}
    start_steps = {int(s["step"]) for s in start["optimizer"]["state"].values()}
    assert max(steps) < min(start_steps)
    # the negative control: the same run without init_from ends with other (fresh) networks
    fresh = load_checkpoint(
        small_train(tmp_path / "fresh", *frozen, "map.height=12", "map.width=12").checkpoint
    )
    assert _max_diff(fresh["model"], start["model"]) > 1e-3


def test_a_checkpoint_with_other_networks_is_refused_before_work(tiny_run, tmp_path):
    init = f"train.init_from={tiny_run / 'checkpoints' / 'last.pt'}"
    with pytest.raises(ValueError, match=r"train.init_from.*model.hidden=128 \(now 64\)"):
        small_train(tmp_path / "run", *PPO_TINY, init, "model.hidden=64")
    assert not (tmp_path / "run" / "checkpoints").exists()
    with pytest.raises(ValueError, match=r"train.init_from.*observation shape"):
        small_train(tmp_path / "run", *PPO_TINY, init, "fov.size=9")


def test_the_cli_names_the_key_of_a_missing_or_conflicting_start(tiny_run, tmp_path):
    missing = run_app(
        "train.py",
        *TINY_TRAIN,
        *PPO_TINY,
        f"train.init_from={tmp_path / 'nope.pt'}",
        f"hydra.run.dir={tmp_path}",
    )
    assert missing.returncode != 0
    assert "train.init_from" in missing.stderr and "nope.pt" in missing.stderr
    init = f"train.init_from={tiny_run}/checkpoints/last.pt"
    both = run_app(
        "train.py",
        *TINY_TRAIN,
        *PPO_TINY,
        "train.imitation=fov_replan",
        init,
        f"hydra.run.dir={tmp_path / 'b'}",
    )
    assert both.returncode != 0
    assert "train.imitation" in both.stderr and "train.init_from" in both.stderr


def test_a_run_started_from_a_checkpoint_resumes_from_its_own(tiny_run, tmp_path):
    """Resuming a fine-tuning run continues its own last.pt; the init_from checkpoint is not read again."""
    init_file = tmp_path / "init.pt"
    shutil.copy(tiny_run / "checkpoints" / "last.pt", init_file)
    run = tmp_path / "run"
    small_train(run, *PPO_TINY, f"train.init_from={init_file}", "train.total_frames=256")
    init_file.unlink()  # gone: a resume that read it again would fail
    result = small_train(
        run, *PPO_TINY, f"train.init_from={init_file}", "train.total_frames=512", "train.resume=auto"
    )
    assert result.frames == 512
    assert compose_cfg(*TINY_TRAIN).train.get("init_from") is None  # not set unless asked for
