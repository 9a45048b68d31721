"""``train.init_from``: a fresh run that starts from another checkpoint's networks (fine-tuning), with a
fresh optimizer and its own frame count; checkpoints whose networks do not fit are refused before work."""

from __future__ import annotations

import shutil

import pytest
import torch

from hybridnav.checkpoint import load_checkpoint
from hybridnav.training.export import export_model

from conftest import DQN_TINY, PPO_TINY, TINY_TRAIN, compose_cfg, run_app, small_train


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
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    truncated = run_app(
        "train.py", *TINY_TRAIN, *PPO_TINY, f"train.init_from={bad}", f"hydra.run.dir={tmp_path}"
    )
    assert truncated.returncode != 0
    assert "config key 'train.init_from'" in truncated.stderr and "bad.pt is truncated" in truncated.stderr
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


def test_an_exported_model_gives_the_actor_and_the_critic_starts_fresh(tiny_run, tmp_path):
    """A model file (``export_model``: the actor only) starts the actor; the critic is fresh and trains
    alone for ``imitation.critic_warmup_batches`` batches, so the actor is unchanged after them."""
    model = tmp_path / "model.pt"
    export_model(tiny_run / "checkpoints" / "last.pt", model)
    start = load_checkpoint(model)
    run = small_train(
        tmp_path / "run", *PPO_TINY, f"train.init_from={model}", "imitation.critic_warmup_batches=2",
        "train.total_frames=512", "algo.lr=1e-2",
    )  # fmt: skip
    tuned = load_checkpoint(run.checkpoint)
    assert _max_diff(tuned["model"], start["model"]) == 0.0  # two batches of critic warm-up only
    full = load_checkpoint(tiny_run / "checkpoints" / "last.pt")
    assert _max_diff(tuned["critic"], full["critic"]) > 1e-3  # not the run's critic: a fresh one
    # the control: without the warm-up the actor trains from the first batch
    moved = small_train(
        tmp_path / "moved", *PPO_TINY, f"train.init_from={model}", "imitation.critic_warmup_batches=0",
        "train.total_frames=512", "algo.lr=1e-2",
    )  # fmt: skip
    assert _max_diff(load_checkpoint(moved.checkpoint)["model"], start["model"]) > 1e-4


def test_a_dqn_model_file_starts_the_online_and_the_target_network(tmp_path):
    first = small_train(tmp_path / "dqn", *DQN_TINY, "algo=dqn")
    model = tmp_path / "dqn.pt"
    export_model(first.checkpoint, model)
    frozen = ("algo=dqn", *DQN_TINY, "algo.lr=1e-12", "train.total_frames=256", f"train.init_from={model}")
    tuned = load_checkpoint(small_train(tmp_path / "tuned", *frozen).checkpoint)
    start = load_checkpoint(model)
    assert _max_diff(tuned["model"], start["model"]) < 1e-6
    prefix = "target_value_network_params.module.0.module."
    target = {k.removeprefix(prefix): v for k, v in tuned["target_model"].items() if k.startswith(prefix)}
    assert target.keys() == start["model"].keys()
    assert _max_diff(target, start["model"]) < 1e-6  # the target is the model file's network, not a fresh one
