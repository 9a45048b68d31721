"""``train.collector=distributed``: real torch.distributed workers (launchers mp and submitit, the latter
on submitit's local executor), checkpoints, resume, logs, signals, and the bad-input contract; the Slurm
job script is checked up to submission."""

from __future__ import annotations

import logging
import pickle
import signal
import socket
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hybridnav.checkpoint import load_checkpoint
from hybridnav.training import train
from hybridnav.training.config import run_settings
from hybridnav.training.distributed import JOB_NAME, submitit_parameters, worker_executor

from conftest import PPO_TINY, TINY_TRAIN, compose_cfg, run_app, signal_on_log_line, wait_until_gone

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


SUBMITIT_LOCAL = ["train.distributed_launcher=submitit", "train.submitit.cluster=local"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The tiny run trained twice from the same seed: its workers started by mp, then as submitit jobs
    on submitit's local executor."""
    root = tmp_path_factory.mktemp("distributed")
    out = {}
    for launcher, extra in (("mp", []), ("submitit", SUBMITIT_LOCAL)):
        run = root / launcher
        result = train(compose_cfg(*TINY, *extra), run)
        assert result.frames == 768 and result.batches == 3 and result.stopped_by is None
        out[launcher] = run
    return out


def test_two_local_workers_train_the_same_run_with_mp_and_with_submitit(runs):
    """Two workers feed PPO: last.pt holds all 768 frames, the scalars are logged per batch against
    frames, and the run whose workers are submitit jobs ends with the same networks as the one whose
    workers are mp processes (lockstep weights, workers seeded seed + i however they start)."""
    ckpts = {name: load_checkpoint(run / "checkpoints" / "last.pt") for name, run in runs.items()}
    for name, ck in ckpts.items():
        assert ck["frames"] == 768 and ck["config"]["train"]["collector"] == "distributed"
        assert ck["config"]["train"]["distributed_launcher"] == name
        assert ck["run_state"] is None  # the envs live in the workers
        ea = EventAccumulator(str(runs[name]))
        ea.Reload()
        assert [e.step for e in ea.Scalars("train/fps")] == [256, 512, 768]
    for net in ("model", "critic"):
        for key, value in ckpts["mp"][net].items():
            assert torch.equal(value, ckpts["submitit"][net][key]), (net, key)


def test_submitit_workers_are_jobs_with_their_files_in_the_run_dir(runs):
    """One submitted job per worker, its pickle, log and result under <run dir>/submitit; the mp run
    submits nothing."""
    folder = runs["submitit"] / "submitit"
    submitted = sorted(folder.glob("*_submitted.pkl"))
    assert len(submitted) == 2, sorted(folder.iterdir())
    for pkl in submitted:
        job = pkl.name.removesuffix("_submitted.pkl")
        outcome, _ = pickle.loads((folder / f"{job}_0_result.pkl").read_bytes())  # written by the job
        assert outcome == "success"  # the worker ran to its end and returned
        assert (folder / f"{job}_0_log.out").exists() and (folder / f"{job}_0_log.err").exists()
    assert not (runs["mp"] / "submitit").exists()


def test_a_distributed_run_resumes_from_its_checkpoint(runs, tmp_path, caplog):
    """A distributed run's last.pt resumes (not exactly: the envs were in the workers), with the
    optimizer, frame and batch counters carried on, here with its workers started the other way."""
    source = runs["mp"] / "checkpoints" / "last.pt"
    with caplog.at_level(logging.WARNING, logger="hybridnav.train"):
        result = train(
            compose_cfg(*TINY, *SUBMITIT_LOCAL, "train.total_frames=1024", f"train.resume={source}"), tmp_path
        )
    assert result.frames == 1024 and result.batches == 4
    assert "not exactly: it was written by a run with train.collector=multi or distributed" in caplog.text
    before, after = load_checkpoint(source), load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert after["frames"] == 1024 and after["batches"] == 4

    def adam_steps(ck):
        return {int(state["step"]) for state in ck["optimizer"]["state"].values()}

    (steps_before,), (steps_after,) = adam_steps(before), adam_steps(after)
    assert 3 * steps_after == 4 * steps_before  # one more batch on the checkpoint's optimizer
    ea = EventAccumulator(str(tmp_path))
    ea.Reload()
    assert [e.step for e in ea.Scalars("train/fps")] == [1024]


def _error(*overrides: str) -> str:
    """The one-line error ``run_settings`` raises for the tiny run with ``overrides``."""
    with pytest.raises(ValueError) as info:
        run_settings(compose_cfg(*TINY, *overrides))
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize(
    ("override", "key", "value"),
    [
        ("train.collector=ray", "train.collector", "'ray'"),
        ("train.distributed_launcher=slurm", "train.distributed_launcher", "'slurm'"),
        ("train.distributed_backend=nccl", "train.distributed_backend", "'nccl'"),
        ("train.distributed_port=70000", "train.distributed_port", "70000"),
        ("train.distributed_address=10.0.0.7", "train.distributed_address", "'10.0.0.7'"),  # with mp
    ],
)
def test_bad_distributed_settings_name_the_key(override, key, value):
    message = _error(override)
    assert message.startswith(f"config key '{key}'") and value in message, message


@pytest.mark.parametrize(
    ("override", "key", "value"),
    [
        ("train.submitit.cluster=pbs", "train.submitit.cluster", "'pbs'"),
        ("train.submitit.partition=''", "train.submitit.partition", "''"),
        ("train.submitit.account='my account'", "train.submitit.account", "'my account'"),
        ("train.submitit.timeout_min=0", "train.submitit.timeout_min", "0"),
        ("train.submitit.cpus_per_worker=0", "train.submitit.cpus_per_worker", "0"),
        ("train.submitit.gpus_per_worker=-1", "train.submitit.gpus_per_worker", "-1"),
        ("train.submitit.mem_gb=0", "train.submitit.mem_gb", "0.0"),
        (
            "+train.submitit.additional_parameters.constraint=null",
            "train.submitit.additional_parameters.constraint",
            "None",
        ),
    ],
)
def test_bad_submitit_job_settings_name_the_key(override, key, value):
    message = _error(*SUBMITIT_LOCAL, override)
    assert message.startswith(f"config key '{key}'") and value in message, message


def test_submitit_without_the_package_is_an_error_naming_the_launcher(monkeypatch):
    monkeypatch.setitem(sys.modules, "submitit", None)  # what an install without the extra imports
    message = _error(*SUBMITIT_LOCAL)
    assert message.startswith("config key 'train.distributed_launcher' is 'submitit'"), message
    assert 'pip install -e ".[distributed]"' in message


@pytest.mark.parametrize(
    ("address", "why"),
    [
        ("198.51.100.1", "the trainer cannot listen on 198.51.100.1"),  # TEST-NET-2: no host has it
        ("no-such-host.invalid", "does not resolve"),
    ],
)
def test_an_address_the_trainer_cannot_take_is_an_error_naming_it(address, why):
    message = _error(*SUBMITIT_LOCAL, f"train.distributed_address={address}")
    assert message.startswith(f"config key 'train.distributed_address' ('{address}')"), message
    assert why in message, message


def test_slurm_workers_cannot_reach_a_loopback_trainer():
    message = _error(
        "train.distributed_launcher=submitit",
        "train.submitit.cluster=slurm",
        "train.distributed_address=127.0.0.1",
    )
    assert message.startswith("config key 'train.distributed_address' ('127.0.0.1')"), message
    assert "loopback" in message


def test_slurm_where_sbatch_is_missing_is_an_error_naming_the_cluster(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))  # a PATH without sbatch, wherever the test runs
    message = _error("train.distributed_launcher=submitit", "train.submitit.cluster=slurm")
    assert message.startswith("config key 'train.submitit.cluster' is 'slurm'"), message
    assert "sbatch" in message


def test_the_slurm_worker_jobs_carry_the_submitit_settings(tmp_path):
    """Up to submission (no Slurm here): train.submitit becomes the keywords handed to submitit for each
    worker job, submitit accepts them, and its sbatch writer turns them into the job's #SBATCH lines."""
    from submitit.slurm.slurm import _make_sbatch_string

    overrides = [
        "train.submitit.partition=cpu",
        "train.submitit.account=rl",
        "train.submitit.qos=high",
        "train.submitit.timeout_min=90",
        "train.submitit.cpus_per_worker=8",
        "train.submitit.mem_gb=16",
        "train.submitit.setup=[module load python,source .venv/bin/activate]",
        "+train.submitit.additional_parameters.constraint=skylake",
    ]
    local = run_settings(compose_cfg(*TINY, *SUBMITIT_LOCAL, *overrides)).train.submitit  # validated
    params = submitit_parameters(replace(local, cluster="slurm"))
    assert params == {
        "name": JOB_NAME,
        "timeout_min": 90,
        "mem_gb": 16.0,
        "slurm_partition": "cpu",
        "slurm_account": "rl",
        "slurm_qos": "high",
        "slurm_cpus_per_task": 8,
        "slurm_setup": ["module load python", "source .venv/bin/activate"],
        "slurm_additional_parameters": {"constraint": "skylake"},
    }  # gpus_per_worker=0: no --gpus-per-node line at all
    worker_executor(local, tmp_path)  # submitit checks every slurm_ keyword against its Slurm executor's
    # submitit's AutoExecutor hands Slurm the generic keywords as time / job_name / mem
    slurm = {k.removeprefix("slurm_"): v for k, v in params.items() if k.startswith("slurm_")}
    script = _make_sbatch_string(
        command="python -u -m submitit.core._submit", folder=tmp_path, time=90, job_name=JOB_NAME,
        mem="16GB", **slurm,
    )  # fmt: skip
    for line in (
        "#SBATCH --partition=cpu",
        "#SBATCH --account=rl",
        "#SBATCH --qos=high",
        "#SBATCH --time=90",
        "#SBATCH --cpus-per-task=8",
        "#SBATCH --mem=16GB",
        "#SBATCH --constraint=skylake",
        f"#SBATCH --job-name={JOB_NAME}",
        "module load python",
    ):
        assert line in script.splitlines(), (line, script)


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


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_workers_survive_sigterm_and_are_shut_down(tmp_path):
    """SIGTERM to the whole job: the workers ignore it, the trainer finishes the batch, writes last.pt,
    shuts the workers down and exits 143, and none of the workers is left behind (train.py's app in
    this process; the signal reaches it and its workers while the loop logs its first batch)."""
    run = tmp_path / "run"
    with signal_on_log_line(signal.SIGTERM, "frames 256/", job=True) as trigger:
        app = run_app("train.py", *TINY, "train.total_frames=100000000", f"hydra.run.dir={run}")
    out = app.stdout + app.stderr
    assert len(trigger.signalled) >= 2, f"expected the collector's worker processes, got {trigger.signalled}"
    assert trigger.survivors == sorted(trigger.signalled), "a worker died of the signal"
    assert app.returncode == 143, out[-3000:]
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    assert 256 <= ck["frames"] < 100_000_000 and ck["frames"] % 256 == 0
    left = wait_until_gone(trigger.signalled)
    assert not left, f"worker processes still alive after the run ended: {left}"
