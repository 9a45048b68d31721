"""Resuming: ``train.resume=auto`` in place (one event stream, the run's best.pt) and exact resume (a run
stopped at a batch boundary and resumed ends bit-identical to the uninterrupted run)."""

from __future__ import annotations

import csv
import logging
import os
import re
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hybridnav.checkpoint import load_checkpoint, save_checkpoint
from hybridnav.env import GridNavEnv
from hybridnav.training import run_state, train
from hybridnav.training.config import run_settings

from conftest import compose_cfg, run_app, settings

# 20 x 20 maps, a pool of 8 worlds replaced every 16 episodes (so checkpoints hold in-flight worlds of
# earlier pools), 8 envs, 256-frame batches: a few seconds per run.
RUN = [
    "map.height=20",
    "map.width=20",
    "map.pool_size=8",
    "map.pool_reuse=2",
    "train.num_envs=8",
    "train.frames_per_batch=256",
    "train.eval_every=512",
    "train.eval_episodes=4",
    "train.checkpoint_every=256",
    "train.num_threads=1",
    "train.progress=lines",
    "train.resume=auto",
    "seed=3",
]
ROOT = Path(__file__).resolve().parents[1]
#: wall-clock rates: the only logged scalars that differ between two identical runs
TIMING_TAGS = {"train/fps", "time/collect_fps", "time/update_fps"}


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of the run directory's event stream as TensorBoard reads it: (step, value) pairs."""
    ea = EventAccumulator(str(run_dir))
    ea.Reload()
    return {tag: [(e.step, e.value) for e in ea.Scalars(tag)] for tag in ea.Tags()["scalars"]}


def max_weight_difference(a: dict, b: dict) -> float:
    """Largest absolute difference between the networks of two checkpoints (actor and critic)."""
    nets = ("model", "critic")
    return max((a[n][k].float() - b[n][k].float()).abs().max().item() for n in nets for k in a[n])


#: without annealing the learning rate does not depend on train.total_frames: a run stopped early is the
#: start of the longer run
PPO = ["algo.minibatch_size=128", "algo.anneal_lr=false"]


def run(run_dir: Path, total_frames: int, *extra: str):
    algo = [] if "algo=dqn" in extra else PPO
    return train(compose_cfg(*RUN, *algo, f"train.total_frames={total_frames}", *extra), run_dir)


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> Path:
    """The uninterrupted run: 4 batches."""
    run_dir = tmp_path_factory.mktemp("straight")
    run(run_dir, 1024)
    return run_dir


@pytest.fixture(scope="module")
def half(tmp_path_factory) -> Path:
    """The same run stopped after 2 batches (copy it before continuing it)."""
    run_dir = tmp_path_factory.mktemp("half")
    run(run_dir, 512)
    return run_dir


def test_resume_auto_continues_in_place_in_one_event_stream(tmp_path):
    """resume=auto starts fresh in an empty run dir, then continues from its last.pt in the same dir:
    each step is logged once, even the steps a stopped run logged after its last checkpoint."""
    run_dir = tmp_path / "run"
    assert run(run_dir, 512).frames == 512  # nothing to resume: a fresh start
    at_512 = tmp_path / "last_512.pt"
    shutil.copy(run_dir / "checkpoints" / "last.pt", at_512)
    run(run_dir, 768)  # continues in place to 768
    assert load_checkpoint(run_dir / "checkpoints" / "last.pt")["frames"] == 768
    # as if the run had been killed after logging frame 768 but before its checkpoint there
    shutil.copy(at_512, run_dir / "checkpoints" / "last.pt")
    result = run(run_dir, 1024)
    assert result.frames == 1024 and result.batches == 4
    logged = scalars(run_dir)
    for tag in ("train/fps", "train/success_rate", "loss/objective"):
        assert [step for step, _ in logged[tag]] == [256, 512, 768, 1024], tag
    assert [step for step, _ in logged["eval/success_rate"]] == [512, 1024]  # 768 (the end of the 2nd) purged
    assert len(list(run_dir.glob("events.out.tfevents.*"))) == 3  # one file per start, read as one stream
    assert len(list((run_dir / "hparams").glob("events.out.tfevents.*"))) == 1
    assert not (tmp_path / "outputs").exists()
    # best.pt holds the best evaluation of the whole run, first reached
    evals = logged["eval/success_rate"]
    top = max(v for _, v in evals)
    best = load_checkpoint(run_dir / "checkpoints" / "best.pt")
    assert best["best_eval_success"] == pytest.approx(top)
    assert best["frames"] == next(step for step, v in evals if v == top)


def test_resume_auto_after_a_start_that_died_before_its_first_checkpoint_logs_each_step_once(tmp_path):
    run_dir = tmp_path / "run"
    run(run_dir, 512, "train.eval_every=0")
    shutil.rmtree(run_dir / "checkpoints")  # as if killed after logging, before writing a checkpoint
    assert run(run_dir, 512, "train.eval_every=0").frames == 512  # a fresh start in the same dir
    assert [step for step, _ in scalars(run_dir)["train/episodes"]] == [256, 512]
    ea = EventAccumulator(str(run_dir))
    ea.Reload()
    assert len(ea.Tensors("config/text_summary")) == 1


def test_resume_auto_of_a_finished_run_does_nothing(tmp_path):
    run_dir = tmp_path / "run"
    run(run_dir, 256, "train.eval_every=0")
    files = sorted(p.name for p in run_dir.iterdir())
    result = run(run_dir, 256, "train.eval_every=0")
    assert result.frames == 256 and result.checkpoint == run_dir / "checkpoints" / "last.pt"
    assert sorted(p.name for p in run_dir.iterdir()) == files  # no new event file


def test_resume_auto_in_place_keeps_one_row_per_step_in_csv_logs(tmp_path):
    run_dir = tmp_path / "run"
    run(run_dir, 512, "logger=csv", "train.eval_every=0")
    at_512 = tmp_path / "last_512.pt"
    shutil.copy(run_dir / "checkpoints" / "last.pt", at_512)
    run(run_dir, 768, "logger=csv", "train.eval_every=0")
    shutil.copy(at_512, run_dir / "checkpoints" / "last.pt")
    run(run_dir, 1024, "logger=csv", "train.eval_every=0")
    with open(run_dir / "csv" / "scalars" / "train" / "episode_length.csv") as f:
        steps = [int(row[0]) for row in csv.reader(f)]
    assert steps == [256, 512, 768, 1024]


def test_a_run_stopped_at_a_batch_boundary_and_resumed_is_bit_identical(tmp_path, straight, half):
    """2 batches, stop, resume to 4 (in place): the same weights, optimizer state and logged scalars as
    the 4 uninterrupted batches, over pool replacements with episodes in flight."""
    run_dir = tmp_path / "resumed"
    shutil.copytree(half, run_dir)
    stopped = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    assert stopped["run_state"]["env"]["pool"]["kept"] is not None  # in-flight worlds of an earlier pool
    run(run_dir, 1024)
    a = load_checkpoint(straight / "checkpoints" / "last.pt")
    b = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    assert max_weight_difference(a, b) == 0.0
    adam_a, adam_b = a["optimizer"]["state"], b["optimizer"]["state"]
    for state_a, state_b in zip(adam_a.values(), adam_b.values(), strict=True):
        assert all(torch.equal(state_a[k], state_b[k]) for k in state_a)
    logged_a, logged_b = scalars(straight), scalars(run_dir)
    assert set(logged_a) == set(logged_b)
    for tag in sorted(set(logged_a) - TIMING_TAGS):
        assert logged_a[tag] == logged_b[tag], tag


def test_a_checkpoint_without_run_state_resumes_with_fresh_worlds(tmp_path, straight, half, caplog):
    """A checkpoint from before run states (or from collector=multi) still resumes, not exactly, and the
    log says why."""
    old = load_checkpoint(half / "checkpoints" / "last.pt")
    del old["run_state"]
    save_checkpoint(tmp_path / "old.pt", old)
    with caplog.at_level(logging.WARNING, logger="hybridnav.train"):
        result = run(tmp_path / "second", 1024, f"train.resume={tmp_path / 'old.pt'}")
    assert result.frames == 1024
    assert "not exactly: it carries no run state" in caplog.text
    a = load_checkpoint(straight / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "second" / "checkpoints" / "last.pt")
    assert max_weight_difference(a, b) > 0.0  # fresh worlds: another run from frame 512 on


def test_a_resume_with_another_env_count_is_not_exact_and_says_why(half):
    payload = load_checkpoint(half / "checkpoints" / "last.pt")
    assert run_state.why_not_exact(payload, run_settings(payload["config"])) is None
    config = {**payload["config"], "train": {**payload["config"]["train"], "num_envs": 16}}
    why = run_state.why_not_exact(payload, run_settings(config))
    assert why == "the stored in-flight episodes do not fit this run: train.num_envs=8 (now 16)"


DQN = [
    "algo=dqn",
    "algo.batch_size=32",
    "algo.learning_starts=256",
    "algo.buffer_size=1024",
    "algo.updates_per_batch=4",
    "algo.target_update_interval=3",  # copies between checkpoints: the copy counter must carry over
    "algo.eps_frames=2048",
    "train.eval_every=0",
]


def test_dqn_with_its_replay_buffer_saved_resumes_bit_identical(tmp_path):
    """With train.save_replay_buffer a DQN run stopped after 2 batches and resumed ends as the 4
    uninterrupted batches (online and target network); without it the resume says it is not exact."""
    run(tmp_path / "straight", 1024, *DQN)
    run(tmp_path / "resumed", 512, *DQN, "train.save_replay_buffer=true")
    stored = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    assert len(stored["replay_buffer"]["_storage"]["_storage"]["observation"]) == 1024
    assert "replay_buffer" not in load_checkpoint(tmp_path / "resumed" / "checkpoints" / "best.pt")
    run(tmp_path / "resumed", 1024, *DQN, "train.save_replay_buffer=true")
    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    for net in ("model", "target_model"):
        assert all(torch.equal(a[net][k], b[net][k]) for k in a[net]), net
    assert scalars(tmp_path / "straight")["loss/td"] == scalars(tmp_path / "resumed")["loss/td"]
    del stored["replay_buffer"]  # as written without train.save_replay_buffer
    why = run_state.why_not_exact(stored, run_settings(stored["config"]))
    assert why == "its DQN replay buffer is not stored (train.save_replay_buffer=false); it refills"


@pytest.mark.parametrize("prefetch_thread", [False, True], ids=["prefetch-sync", "prefetch-thread"])
def test_env_run_state_continues_the_same_rollout(prefetch_thread):
    """An env restored from run_state() (into an env built with another seed) steps and resets exactly as
    the original does from there on, across pool replacements."""
    world = settings(
        "map.height=12", "map.width=12", "map.pool_size=4", "map.pool_reuse=1", "env.dynamic_density=0.05",
        f"map.prefetch_thread={prefetch_thread}", "seed=5",
    )  # fmt: skip
    actions = torch.Generator().manual_seed(0)

    def steps(env, td, n):
        outs = []
        for _ in range(n):
            td["action"] = torch.randint(0, 5, (6,), generator=actions)
            out, td = env.step_and_maybe_reset(td)
            outs.append(out["next"].clone())
        return outs, td

    env = GridNavEnv(world, num_envs=6)
    td = env.reset()
    _, td = steps(env, td, 40)
    state = env.run_state()
    generation = env.pool_generation
    actions_state = actions.get_state()
    expected, _ = steps(env, td.clone(), 80)
    assert env.pool_generation > generation  # the continuation replaces the pool

    other = GridNavEnv(world.__class__(**{**world.__dict__, "seed": 99}), num_envs=6)
    other.reset()
    other.load_run_state(state)
    actions.set_state(actions_state)
    got, _ = steps(other, td.clone(), 80)
    for a, b in zip(expected, got, strict=True):
        assert (a == b).all()
    env.close()
    other.close()


def test_a_pool_that_regenerates_differently_is_refused():
    world = settings("map.height=12", "map.width=12", "map.pool_size=4", "seed=5")
    env = GridNavEnv(world, num_envs=2)
    state = env.run_state()
    state["pool"]["seed"] += 1
    with pytest.raises(ValueError, match="generates other worlds than the stored ones"):
        GridNavEnv(world, num_envs=2).load_run_state(state)


def _pids_running(*parts: str) -> list[int]:
    """Live processes whose command line contains every string of ``parts`` (read from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # gone meanwhile
            continue
        if all(p in cmdline for p in parts):
            found.append(int(entry))
    return found


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")
def test_a_job_signalled_before_its_time_limit_is_requeued_and_ends_as_the_uninterrupted_run(tmp_path):
    """The Slurm path on submitit's local executor (hydra/launcher=submitit_local): SIGUSR2, the pre-timeout
    signal, reaches the job while it trains; it writes last.pt and hands over to submitit, which requeues
    it; the requeued job continues in the same job directory (train.resume=auto) and ends with the
    weights and logged scalars of an uninterrupted run, learning-rate annealing included."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    sweep = tmp_path / "sweep"
    overrides = [*RUN, *PPO, "algo.anneal_lr=true", "train.total_frames=2048", "train.eval_every=1024",
                 "train.checkpoint_every=1024", "train.log_every=256"]  # fmt: skip
    task: list[int] = []

    def signal_the_job() -> None:  # what Slurm sends signal_delay_s before the time limit
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            logs = list(sweep.glob("*/train.log"))
            if logs and "frames 256/" in logs[0].read_text():  # the job's loop runs
                task.extend(_pids_running("submitit.core._submit", str(sweep)))
                if len(task) == 1:
                    os.kill(task[0], signal.SIGUSR2)
                return
            time.sleep(0.05)

    watcher = threading.Thread(target=signal_the_job, daemon=True)
    watcher.start()
    # train.py's multirun in this process; submitit starts the job (and the requeued job) as processes
    app = run_app("train.py", "-m", "hydra/launcher=submitit_local", f"hydra.sweep.dir={sweep}", *overrides)
    watcher.join()
    assert len(task) == 1, f"expected the one job process, found {task}"
    assert app.returncode == 0, (app.stdout + app.stderr)[-3000:]
    (job,) = [p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith(".")]
    log_text = (job / "train.log").read_text()
    assert "SIGUSR2: checkpoint written; handing the job to the scheduler's requeue" in log_text
    stopped_at = int(re.search(r"resumed from \S+ at frame (\d+) in place", log_text).group(1))
    assert 256 <= stopped_at < 2048
    resumed = load_checkpoint(job / "checkpoints" / "last.pt")
    assert resumed["frames"] == 2048
    straight_dir = tmp_path / "straight"
    train(compose_cfg(*overrides), straight_dir)
    assert max_weight_difference(load_checkpoint(straight_dir / "checkpoints" / "last.pt"), resumed) == 0.0
    logged_a, logged_b = scalars(straight_dir), scalars(job)
    assert [s for s, _ in logged_b["train/episodes"]] == list(range(256, 2049, 256))  # each step once
    for tag in sorted(set(logged_a) - TIMING_TAGS):
        assert logged_a[tag] == logged_b[tag], tag
