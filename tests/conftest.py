"""Shared helpers: compose the real Hydra config tree, build hand-made worlds, train tiny runs and run the
command-line apps in process."""

from __future__ import annotations

import contextlib
import importlib
import io
import logging
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from hybridnav.compose import VERSION_BASE
from hybridnav.config import world_settings

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
#: A 7 x 9 map (``parse_ascii_map``) with a wall and two gaps: from the start (distance 12) the upper gap is
#: shorter, from the lower rows the lower one; the goal is right of the wall.
WALLED = """
S...#....
....#....
.........
....#....
....#...G
....#....
.........
"""
MAPS = ROOT / "data" / "movingai"
#: a training run small enough for a test: 10 x 10 maps, 16 envs, 256-frame batches, one thread
TINY_RUN = [
    "map.height=10",
    "map.width=10",
    "map.pool_size=8",
    "map.pool_reuse=4",
    "train.num_envs=16",
    "train.frames_per_batch=256",
    "train.num_threads=1",
    "train.progress=lines",
]
#: TINY_RUN for three batches (768 frames): logs and a checkpoint every batch, evaluations at 512 and 768
TINY_TRAIN = [
    *TINY_RUN,
    "train.total_frames=768",
    "train.eval_every=512",
    "train.eval_episodes=4",
    "train.checkpoint_every=256",
    "train.log_every=256",
]
#: the worlds of the imitation tests: 20 x 20 maps, a pool of 128, 2 % moving obstacles
IMITATION_WORLDS = (
    "map.height=20",
    "map.width=20",
    "map.pool_size=128",
    "map.prefetch=false",
    "env.dynamic_density=0.02",
)
#: PPO on TINY_RUN's batches: two minibatches per epoch
PPO_TINY = ["algo.minibatch_size=128"]
#: DQN on TINY_RUN's batches: learning starts after the first batch
DQN_TINY = [
    "algo.batch_size=32",
    "algo.learning_starts=256",
    "algo.buffer_size=1024",
    "algo.updates_per_batch=2",
]


#: The files whose tests start processes or train for many seconds, the longest first. They are collected
#: before the others, and the scheduler (``--dist loadfile --no-loadscope-reorder``) hands files out in
#: collection order, so these start at once on separate workers and the many short files fill in around
#: them, instead of one long file starting last and running alone.
LONG_FILES = (
    "test_distributed.py",
    "test_train.py",
    "test_train_learning.py",
    "test_resume.py",
    "test_wheel.py",
    "test_eval_cli.py",
    "test_experts.py",
)


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: one worker per CPU (``--maxprocesses`` caps it)."""
    return os.cpu_count() or 1


def pytest_configure(config: pytest.Config) -> None:
    """An xdist worker computes on one thread, and so do the processes its tests start: the workers
    share the CPUs already, and more compute threads than CPUs only spin against each other."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ["OMP_NUM_THREADS"] = "1"
        import torch

        torch.set_num_threads(1)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        name = item.path.name
        return LONG_FILES.index(name) if name in LONG_FILES else len(LONG_FILES)

    items.sort(key=rank)  # stable: the order inside a file, and of the other files, is kept


def compose_cfg(*overrides: str, config_name: str = "config"):
    """The composed root config, exactly as ``train.py`` would see it."""
    with initialize_config_dir(config_dir=str(CONF), version_base=VERSION_BASE):
        return compose(config_name, overrides=list(overrides))


def compose_eval(*overrides: str):
    """The composed ``eval.py`` root config (``conf/eval.yaml``), progress bar off."""
    with initialize_config_dir(config_dir=str(CONF), version_base=VERSION_BASE):
        return compose("eval", overrides=["eval.progress=false", *overrides])


def settings(*overrides: str):
    return world_settings(compose_cfg(*overrides))


def small_train(run: Path, *overrides: str):
    """What ``python train.py *TINY_TRAIN *overrides hydra.run.dir=run`` trains, in this process (the library
    path; each CLI's own contract has its subprocess tests). Returns the ``TrainResult``."""
    from hybridnav.training import train

    return train(compose_cfg(*TINY_TRAIN, *overrides), run)


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory) -> Path:
    """One run dir of :func:`small_train` with ``PPO_TINY`` (768 frames) for every test that needs a trained
    checkpoint to read, evaluate or resume from: read it, resume it into another dir, copy it before
    changing it."""
    run = tmp_path_factory.mktemp("tiny_run")
    small_train(run, *PPO_TINY)
    return run


@dataclass(frozen=True)
class AppRun:
    """The exit status and the output of a command-line app, as ``subprocess.CompletedProcess`` has them."""

    returncode: int
    stdout: str
    stderr: str


APPS = {"train.py": "hybridnav.apps.train", "eval.py": "hybridnav.apps.eval"}


def run_app(script: str, *args: str, env: dict[str, str] | None = None) -> AppRun:
    """``python script *args`` (``train.py`` or ``eval.py``) in this process: the script's ``main()``, that is
    Hydra's command line, the app, its error handling and exit status, with ``sys.argv`` and ``env`` set and
    stdout / stderr captured; Hydra's logging set-up is undone afterwards. Only the interpreter start-up is
    skipped (each CLI keeps a few subprocess tests of that). An exception that would end the real command
    with a traceback propagates."""
    main = importlib.import_module(APPS[script]).main
    out, err = io.StringIO(), io.StringIO()
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    saved_env = {key: os.environ.get(key) for key in env or {}}
    argv = sys.argv
    code: int | str | None = 0
    try:
        os.environ.update(env or {})
        sys.argv = [script, *args]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
            except SystemExit as exit_:
                code = exit_.code
    finally:
        sys.argv = argv
        for handler in root.handlers:
            if handler not in handlers:
                handler.close()
        root.handlers[:] = handlers
        root.setLevel(level)
        for key, value in saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    if isinstance(code, str):  # sys.exit("message"): the message on stderr, status 1
        err.write(code + "\n")
        code = 1
    return AppRun(code or 0, out.getvalue(), err.getvalue())


@pytest.fixture
def small_cfg():
    """A quick dynamic config: small pool, paper map size."""
    return compose_cfg("map.pool_size=16")


def child_processes() -> list[int]:
    """Live (not zombie) child processes of this process, read from /proc, multiprocessing's resource
    tracker left out (it serves this process, not one run)."""
    children = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:  # gone meanwhile
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # state, ppid, ...
        if int(fields[1]) == os.getpid() and fields[0] != "Z" and b"resource_tracker" not in cmdline:
            children.append(int(entry))
    return children


class SignalOnLogLine(logging.Handler):
    """Sends ``sig`` to this process when the training loop logs the line that starts with ``prefix``;
    with ``job=True`` also to the children this process started since the handler was made (a
    collector's workers), as a scheduler signals every process of a job. ``signalled`` lists them,
    ``survivors`` those still alive half a second later (a process that does not ignore or handle the
    signal is dead by then)."""

    def __init__(self, sig: int, prefix: str, job: bool = False) -> None:
        super().__init__()
        self.sig, self.prefix, self.job, self.sent = sig, prefix, job, False
        self.before = set(child_processes()) if job else set()
        self.signalled: list[int] = []
        self.survivors: list[int] = []

    def emit(self, record: logging.LogRecord) -> None:
        if not self.sent and record.getMessage().startswith(self.prefix):
            self.sent = True
            if self.job:
                self.signalled = [pid for pid in child_processes() if pid not in self.before]
                for pid in self.signalled:
                    os.kill(pid, self.sig)
                time.sleep(0.5)
                self.survivors = sorted(set(self.signalled) & set(child_processes()))
            os.kill(os.getpid(), self.sig)


def _ignored(signum: int, frame: object) -> None:
    """A handler that does nothing (unlike ``SIG_IGN``, not inherited by child processes)."""


@contextlib.contextmanager
def signal_on_log_line(sig: int, prefix: str, job: bool = False):
    """A :class:`SignalOnLogLine` on the ``hybridnav.train`` logger for the ``with`` block, while this
    process ignores ``sig`` (so a run that does not handle it would go on to its end). With ``job=True``
    it ignores it through a Python handler, not ``SIG_IGN``: processes started meanwhile would inherit
    ``SIG_IGN`` and so ignore the signal whether or not the code under test makes them."""
    trigger = SignalOnLogLine(sig, prefix, job)
    logger = logging.getLogger("hybridnav.train")
    previous = signal.signal(sig, _ignored if job else signal.SIG_IGN)
    logger.addHandler(trigger)
    try:
        yield trigger
    finally:
        logger.removeHandler(trigger)
        signal.signal(sig, previous)


def wait_until_gone(pids: list[int], timeout: float = 30.0) -> list[int]:
    """Wait until none of ``pids`` is a live child of this process; the ones still alive after ``timeout``."""
    deadline = time.monotonic() + timeout
    while (left := sorted(set(pids) & set(child_processes()))) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left
