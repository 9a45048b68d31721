"""``train.py`` end to end: real Hydra CLI, TorchRL collectors and losses, TensorBoard event files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hybridnav.checkpoint import load_checkpoint, load_policy
from hybridnav.evaluation import evaluate
from hybridnav.training import train

from conftest import (
    DQN_TINY,
    PPO_TINY,
    TINY_TRAIN,
    AppRun,
    compose_cfg,
    compose_eval,
    run_app,
    signal_on_log_line,
    small_train,
    wait_until_gone,
)

ROOT = Path(__file__).resolve().parents[1]
TRAIN_TAGS = {"train/success_rate", "train/collision_rate", "train/episode_reward", "train/episode_length"}
ALWAYS_TAGS = {"train/fps", "eval/success_rate", "eval/collision_rate"}


def run_train(*overrides: str, timeout: float = 240) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "train.py", *overrides],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return proc


def scalar_tags(run_dir: Path) -> dict[str, list]:
    ea = EventAccumulator(str(run_dir))
    ea.Reload()
    return {tag: ea.Scalars(tag) for tag in ea.Tags()["scalars"]}


def check_ok(proc: subprocess.CompletedProcess | AppRun) -> None:
    assert proc.returncode == 0, f"train.py failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"


@pytest.mark.parametrize(
    "algo, extra, loss_tags, cli",
    [
        ("ppo", PPO_TINY, {"loss/objective", "loss/critic", "loss/entropy"}, True),
        ("ppo_paper", PPO_TINY, {"loss/objective", "loss/critic"}, False),
        ("dqn", DQN_TINY, {"loss/td", "train/epsilon"}, False),
    ],
)
def test_training_logs_and_checkpoints(tmp_path, algo, extra, loss_tags, cli):
    """Every algorithm logs its scalars and writes loadable checkpoints; ``ppo`` through ``train.py``
    (the CLI writes into Hydra's run dir), the others through the same library call in process."""
    run = tmp_path / "run"
    if cli:
        check_ok(run_train(f"algo={algo}", *TINY_TRAIN, *extra, f"hydra.run.dir={run}"))
    else:
        small_train(run, f"algo={algo}", *extra)
    tags = scalar_tags(run)
    missing = (TRAIN_TAGS | ALWAYS_TAGS | loss_tags) - set(tags)
    assert not missing, f"missing TensorBoard scalars {missing}; have {sorted(tags)}"
    assert [e.step for e in tags["train/fps"]] == [256, 512, 768]  # logged against frames
    assert [e.step for e in tags["eval/success_rate"]] == [512, 768]  # periodic + final
    ea = EventAccumulator(str(run))
    ea.Reload()
    assert "config/text_summary" in ea.Tags()["tensors"]
    assert "eval/episode" in ea.Tags()["images"]  # drawn by hybridnav.rendering
    last = load_checkpoint(run / "checkpoints" / "last.pt")
    assert last["algo"] == algo and last["frames"] == 768 and last["batches"] == 3
    assert last["obs_shape"] == [6, 15, 15]
    assert last["config"]["algo"]["name"] == algo and last["config"]["map"]["height"] == 10
    assert {"optimizer", "rng", "model"} <= set(last)
    policy, config = load_policy(run / "checkpoints" / "best.pt")
    obs = torch.rand(3, 6, 15, 15)
    from tensordict import TensorDict

    assert policy(TensorDict({"observation": obs}, [3]))["action"].shape == (3,)
    assert config["train"]["total_frames"] == 768


def test_dynamic_env_without_guidance(tmp_path):
    run = tmp_path / "run"
    small_train(run, "env=dynamic", "guidance=off", *PPO_TINY, "env.dynamic_density=0.03")
    cfg = load_checkpoint(run / "checkpoints" / "last.pt")["config"]
    assert cfg["guidance"] == {
        "name": "off",
        "observe": False,
        "reward": False,
        "replan": False,
        "field": False,
        "field_goal": False,
    }
    assert cfg["env"]["dynamic_density"] == 0.03
    assert TRAIN_TAGS <= set(scalar_tags(run))


def test_multi_process_collector(tmp_path):
    run = tmp_path / "run"
    small_train(run, *PPO_TINY, "train.collector=multi", "train.num_workers=2", "train.num_envs=8")
    assert load_checkpoint(run / "checkpoints" / "last.pt")["frames"] == 768


def test_in_training_evaluation_scores_what_eval_py_scores(tmp_path):
    """Training's periodic evaluation is eval.py's runner and metrics: the final eval/* scalars equal
    what eval.py reports for last.pt on the same worlds (eval.seed = seed + train.eval_seed_offset)."""
    episodes = 12
    run = tmp_path / "run"
    cfg = compose_cfg(*TINY_TRAIN, *PPO_TINY, f"train.eval_episodes={episodes}", "env.dynamic_density=0.05")
    result = train(cfg, run)
    tags = scalar_tags(run)
    logged = {k: tags[f"eval/{k}"][-1].value for k in ("success_rate", "collision_rate", "episode_reward")}
    logged["episode_length"] = tags["eval/episode_length"][-1].value
    overrides = [
        "policy=ppo",
        f"checkpoint={run / 'checkpoints' / 'last.pt'}",
        f"eval.seed={cfg.seed + cfg.train.eval_seed_offset}",
        f"eval.episodes={episodes}",
        f"eval.pool_size={episodes}",
        f"eval.num_envs={episodes}",
    ]
    ev = evaluate(compose_eval(*overrides), tmp_path / "eval", overrides=overrides, echo=False)
    assert result.last_eval_success == ev["success_rate"]
    assert logged == pytest.approx(
        {
            "success_rate": ev["success_rate"],
            "collision_rate": ev["collision_rate"],
            "episode_reward": ev["average_reward"],
            "episode_length": ev["average_steps"],
        }
    )
    assert 0 < ev["average_steps"] < 100  # episodes really ran (10x10 map: at most 100 steps)


def _job_dirs(sweep: Path) -> list[Path]:
    return sorted(p for p in sweep.iterdir() if p.is_dir() and (p / ".hydra").is_dir())


def test_multirun_over_densities_gives_one_readable_dir_per_job(tmp_path):
    sweep = tmp_path / "sweep"
    app = run_app(
        "train.py",
        "-m",
        "map.static_density=0.1,0.2",
        *TINY_TRAIN,
        *PPO_TINY,
        "train.total_frames=256",
        f"hydra.sweep.dir={sweep}",
    )
    check_ok(app)
    jobs = _job_dirs(sweep)
    assert len(jobs) == 2
    assert jobs[0].name.startswith("0_") and "map.static_density=0.1" in jobs[0].name
    assert jobs[1].name.startswith("1_") and "map.static_density=0.2" in jobs[1].name
    for job, density in zip(jobs, (0.1, 0.2), strict=True):
        assert "eval/success_rate" in scalar_tags(job)
        assert load_checkpoint(job / "checkpoints" / "last.pt")["config"]["map"]["static_density"] == density


def test_multirun_with_joblib_launcher(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    sweep = tmp_path / "sweep"
    app = run_app(
        "train.py",
        "-m",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        "seed=1,2",
        *TINY_TRAIN,
        *PPO_TINY,
        "train.total_frames=256",
        f"hydra.sweep.dir={sweep}",
    )
    check_ok(app)
    jobs = _job_dirs(sweep)
    assert len(jobs) == 2
    seeds = sorted(load_checkpoint(j / "checkpoints" / "last.pt")["config"]["seed"] for j in jobs)
    assert seeds == [1, 2]


def test_resume_continues_the_frame_counter(tmp_path, tiny_run):
    second = tmp_path / "second"
    ckpt = tiny_run / "checkpoints" / "last.pt"
    before = load_checkpoint(ckpt)
    small_train(second, *PPO_TINY, "train.total_frames=1280", f"train.resume={ckpt}")
    after = load_checkpoint(second / "checkpoints" / "last.pt")
    assert (before["frames"], after["frames"]) == (768, 1280)
    assert after["batches"] == 5
    steps = [e.step for e in scalar_tags(second)["train/fps"]]
    assert steps == [1024, 1280]  # the resumed run logs frames 769..1280 only
    # the optimizer state carried over: Adam's step counter kept counting
    step_before = before["optimizer"]["state"][0]["step"].item()
    step_after = after["optimizer"]["state"][0]["step"].item()
    assert step_after == step_before + 2 * 4 * 2  # 2 batches x 4 epochs x 2 minibatches
    # the resumed run has its own best.pt, loadable like any checkpoint, from this run's frames
    best = load_checkpoint(second / "checkpoints" / "best.pt")
    assert best["frames"] > before["frames"]
    load_policy(second / "checkpoints" / "best.pt")


def test_resume_with_a_different_model_or_fov_is_refused(tmp_path, tiny_run):
    ckpt = tiny_run / "checkpoints" / "last.pt"

    def cfg(*extra):
        return compose_cfg(*TINY_TRAIN, *PPO_TINY, "train.total_frames=1024", f"train.resume={ckpt}", *extra)

    with pytest.raises(ValueError, match=r"model differs.*model\.hidden=128 \(now 64\)") as err:
        train(cfg("model.hidden=64"), tmp_path / "b")
    assert str(ckpt) in str(err.value)
    with pytest.raises(ValueError, match="observation shape is \\[6, 15, 15\\].*\\[6, 7, 7\\]"):
        train(cfg("fov.size=7"), tmp_path / "c")
    with pytest.raises(ValueError, match="env.dynamic_density"):
        train(cfg("env.dynamic_density=0.05"), tmp_path / "d")
    assert not any((tmp_path / d).exists() for d in "bcd")


def test_bad_cli_values_fail_before_training(tmp_path):
    """A value the config validation refuses: one line naming the key and exit 2 from the real command,
    nothing written; with HYDRA_FULL_ERROR=1 the error itself (a traceback from the real command)."""
    proc = run_train(*TINY_TRAIN, "train.total_frames=100", f"hydra.run.dir={tmp_path / 'r'}")
    assert proc.returncode == 2 and "train.total_frames" in proc.stderr and "below one batch" in proc.stderr
    assert "Traceback" not in proc.stderr and "error: config key 'train.total_frames'" in proc.stderr
    assert not (tmp_path / "r" / "checkpoints").exists()
    with pytest.raises(ValueError, match="fov.size"):  # the full trace on request
        run_app("train.py", "fov.size=4", f"hydra.run.dir={tmp_path / 'f'}", env={"HYDRA_FULL_ERROR": "1"})
    assert not (tmp_path / "f" / "checkpoints").exists()


@pytest.mark.parametrize(
    "sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGUSR2, 140)], ids=lambda x: str(x)
)
def test_a_stop_signal_writes_a_loadable_checkpoint(tmp_path, sig, code):
    """Ctrl-C, a scheduler's SIGTERM and Slurm's pre-timeout SIGUSR2 each end the run after the batch
    with a final, loadable last.pt and the conventional exit status (train.py's app in this process; the
    signal arrives while the loop logs its first batch)."""
    run = tmp_path / "run"
    total = 256 * 8
    overrides = [*TINY_TRAIN, *PPO_TINY, f"train.total_frames={total}", f"hydra.run.dir={run}"]
    with signal_on_log_line(sig, "frames 256/") as trigger:
        app = run_app("train.py", *overrides)
    out = app.stdout + app.stderr
    assert trigger.sent
    assert app.returncode == code, out[-3000:]
    assert signal.Signals(sig).name in out
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    assert 256 <= ck["frames"] < total and ck["frames"] % 256 == 0
    load_policy(run / "checkpoints" / "last.pt")
    assert not [p for p in os.listdir(run / "checkpoints") if p.endswith(".tmp")]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_multi_collector_workers_survive_sigterm_and_are_shut_down(tmp_path):
    """A scheduler's SIGTERM goes to every process of the job: the MultiSyncCollector's workers ignore
    it, the trainer finishes the batch, writes last.pt, shuts the workers down and exits 143, and none of
    the workers is left behind (train.py's app in this process; the signal reaches it and its workers
    while the loop logs its first batch)."""
    run = tmp_path / "run"
    overrides = [
        *TINY_TRAIN,
        *PPO_TINY,
        "train.collector=multi",
        "train.num_workers=2",
        "train.num_envs=8",
        "train.total_frames=100000000",
        f"hydra.run.dir={run}",
    ]
    with signal_on_log_line(signal.SIGTERM, "frames 256/", job=True) as trigger:
        app = run_app("train.py", *overrides)
    out = app.stdout + app.stderr
    assert len(trigger.signalled) >= 2, f"expected the collector's worker processes, got {trigger.signalled}"
    assert trigger.survivors == sorted(trigger.signalled), "a worker died of the signal"
    assert app.returncode == 143, out[-3000:]
    assert "SIGTERM" in out
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    assert 256 <= ck["frames"] < 100_000_000 and ck["frames"] % 256 == 0
    left = wait_until_gone(trigger.signalled)
    assert not left, f"worker processes still alive after the run ended: {left}"


def test_resume_reads_missing_keys_as_their_implicit_defaults():
    """A checkpoint written before env.action_mask, guidance.replan, fov.moving_value, algo.anneal_lr,
    algo.ortho_init and the imitation node existed resumes under a config that keeps their defaults,
    and is refused when one of them changes."""
    import copy

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from hybridnav.training.trainer import check_resume

    def cfg(*extra):
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
            return OmegaConf.to_container(compose("config", overrides=list(extra)), resolve=True)

    old = copy.deepcopy(cfg())
    for group, key in (("env", "action_mask"), ("guidance", "replan"), ("fov", "moving_value")):
        del old[group][key]
    for key in ("anneal_lr", "ortho_init"):
        del old["algo"][key]
    del old["imitation"]
    payload = {"config": old, "obs_shape": [6, 15, 15]}
    before = ("fov.moving_value=-1.0", "algo.anneal_lr=false")  # what those checkpoints were trained with
    check_resume(payload, cfg(*before), [6, 15, 15], Path("old.pt"))
    with pytest.raises(ValueError, match=r"fov\.moving_value=-1\.0 \(now 2\.0\)"):
        check_resume(payload, cfg(before[1]), [6, 15, 15], Path("old.pt"))
    with pytest.raises(ValueError, match=r"algo\.anneal_lr=False \(now True\)"):
        check_resume(payload, cfg(before[0]), [6, 15, 15], Path("old.pt"))
