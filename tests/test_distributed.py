"""``train.collector=distributed``: real torch.distributed workers (launcher mp), checkpoints, logs."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hybridnav.checkpoint import load_checkpoint
from hybridnav.training import train
from hybridnav.training.config import run_settings

from conftest import PPO_TINY, TINY_TRAIN, compose_cfg, run_app

ROOT = Path(__file__).resolve().parents[1]
# TINY_TRAIN's three batches of 256 frames from two workers of 8 envs each, on 10x10 maps.
TINY = [
    *TINY_TRAIN,
    *PPO_TINY,
    "train.num_envs=8",
    "train.eval_every=0",
    "train.eval_image=false",
    "train.collector=distributed",
    "train.num_workers=2",
]


def test_two_local_workers_train_the_same_run_twice(tmp_path):
    """Two mp workers feed PPO: last.pt holds all 768 frames, the scalars are logged per batch against
    frames, and a second run with the same seed ends with the same networks (lockstep weights, seeded
    workers)."""
    runs = []
    for name in ("a", "b"):
        run = tmp_path / name
        result = train(compose_cfg(*TINY), run)
        assert result.frames == 768 and result.batches == 3 and result.stopped_by is None
        runs.append(run)
    ckpts = [load_checkpoint(run / "checkpoints" / "last.pt") for run in runs]
    for ck in ckpts:
        assert ck["frames"] == 768 and ck["config"]["train"]["collector"] == "distributed"
        assert ck["run_state"] is None  # the envs live in the workers
    ea = EventAccumulator(str(runs[0]))
    ea.Reload()
    assert [e.step for e in ea.Scalars("train/fps")] == [256, 512, 768]
    for net in ("model", "critic"):
        for key, value in ckpts[0][net].items():
            assert torch.equal(value, ckpts[1][net][key]), (net, key)


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("train.collector=ray", "train.collector"),
        ("train.distributed_launcher=slurm", "train.distributed_launcher"),
        ("train.distributed_backend=nccl", "train.distributed_backend"),
        ("train.distributed_port=70000", "train.distributed_port"),
    ],
)
def test_bad_distributed_settings_name_the_key(override, key):
    with pytest.raises(ValueError, match=rf"'{key}'"):
        run_settings(compose_cfg(*TINY, override))


def test_a_port_in_use_is_an_error_before_any_world(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("localhost", 0))
        taken.listen()
        port = taken.getsockname()[1]
        app = run_app("train.py", *TINY, f"train.distributed_port={port}", f"hydra.run.dir={tmp_path}")
    assert app.returncode == 2, app.stderr[-2000:]
    lines = [line for line in app.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: config key 'train.distributed_port'"), lines
    assert not (tmp_path / "checkpoints").exists()


def _group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``, read from /proc."""
    members = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:  # gone meanwhile
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # state, ppid, pgrp, ...
        if int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(entry))
    return members


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_workers_survive_sigterm_and_are_shut_down(tmp_path):
    """SIGTERM to the whole job: the workers ignore it, the trainer finishes the batch, writes last.pt,
    shuts the workers down and exits 143, and no process of the run is left behind."""
    run = tmp_path / "run"
    cmd = [sys.executable, "train.py", *TINY, "train.total_frames=100000000", f"hydra.run.dir={run}"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    pgid = proc.pid  # a new session: the run and its workers form process group pgid
    lines = []
    try:
        deadline = time.monotonic() + 180
        for line in proc.stdout:  # wait until the loop runs (workers started, handlers installed)
            lines.append(line)
            if "frames 256/" in line or time.monotonic() > deadline:
                break
        workers = [p for p in _group_members(pgid) if p != proc.pid]
        os.killpg(pgid, signal.SIGTERM)  # as a scheduler does: the whole job, workers included
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(pgid, signal.SIGKILL)
            proc.wait()
    out = "".join(lines) + rest
    assert len(workers) >= 2, f"expected the collector's worker processes, found {workers}\n{out[-3000:]}"
    assert proc.returncode == 143, out[-3000:]
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    assert 256 <= ck["frames"] < 100_000_000 and ck["frames"] % 256 == 0
    deadline = time.monotonic() + 30
    while (left := _group_members(pgid)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left, f"processes of the run still alive after it exited: {left}"
