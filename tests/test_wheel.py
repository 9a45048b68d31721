"""The built wheel works on its own: installed away from the clone, it carries its configs and models.

The module builds the wheel once, from a copy of just the files a build reads, installs it with
``pip install --no-deps --target`` into a temporary folder, and runs it from a temporary working directory
with an interpreter that sees the installed dependencies but not the clone (no ``conf/``, ``models/`` or
sources; the clone's editable install is left out too).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

from hybridnav.resources import pretrained_names

ROOT = Path(__file__).resolve().parents[1]
#: what a build reads: the metadata, the package and the shipped folders
BUILD_INPUTS = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "hybridnav", "conf", "models")
MAX_WHEEL_BYTES = 17_000_000  #: the models are most of it (eleven models: a 15.8 MB wheel)
SMALL_MAP = ["map.height=10", "map.width=10"]


@dataclass(frozen=True)
class Installed:
    wheel: Path  # the built wheel
    site: Path  # where it is installed (--target)
    python: Path  # an interpreter that sees the dependencies and `site`, not the clone
    cwd: Path  # an empty working directory

    def run(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "HYDRA"))}
        env["PYTHONPATH"] = str(self.site)
        return subprocess.run(
            [str(self.python), *args], cwd=self.cwd, env=env, capture_output=True, text=True, timeout=timeout
        )

    def script(self, name: str) -> str:
        """The console script that pip wrote for the wheel's entry point ``name``."""
        return str(self.site / "bin" / name)


def _check(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, f"failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"


def _run(*cmd: str | Path) -> str:
    """Run ``cmd``, check that it succeeds, return its stdout."""
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300)
    _check(proc)
    return proc.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in BUILD_INPUTS:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "_data"))
        else:
            shutil.copy2(path, src / name)
    dist, site, venv = tmp / "dist", tmp / "site", tmp / "venv"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    _run(*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w", dist, src)
    (wheel,) = dist.glob("hybridnav-*.whl")
    _run(*pip, "install", "--no-deps", "--no-index", "--no-compile", "--target", site, wheel)
    # An interpreter with the dependencies (this environment's site-packages, added as a plain path, so
    # that its .pth files, the clone's editable install among them, are not run) and nothing else.
    _run(sys.executable, "-m", "venv", "--without-pip", venv)
    python = venv / "bin" / "python"
    venv_site = Path(_run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").strip())
    deps = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (venv_site / "dependencies.pth").write_text("".join(f"{d}\n" for d in deps))
    cwd = tmp / "cwd"
    cwd.mkdir()
    return Installed(wheel, site, python, cwd)


def test_the_wheel_carries_the_config_tree_and_the_models(installed):
    with zipfile.ZipFile(installed.wheel) as zf:
        names = set(zf.namelist())
    conf = {str(p.relative_to(ROOT)) for p in (ROOT / "conf").rglob("*.yaml")}
    assert {f"hybridnav/_data/{c}" for c in conf} <= names and "hybridnav/_data/conf/config.yaml" in names
    assert {f"hybridnav/_data/models/{m}.pt" for m in pretrained_names()} <= names
    assert not any(n.startswith(("tests/", "benchmarks/", "results/", "conf/", "models/")) for n in names)
    assert installed.wheel.stat().st_size < MAX_WHEEL_BYTES
    entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    with zipfile.ZipFile(installed.wheel) as zf:
        text = zf.read(entry_points).decode()
    assert "hybridnav-train = hybridnav.apps.train:main" in text
    assert "hybridnav-eval = hybridnav.apps.eval:main" in text


def test_installed_package_composes_builds_envs_and_loads_models_away_from_the_clone(installed):
    code = textwrap.dedent(
        f"""
        import sys
        from pathlib import Path
        import gymnasium as gym
        import hybridnav, hybridnav.gym
        from hybridnav.resources import shipped_dir

        site, root = Path({str(installed.site)!r}).resolve(), Path({str(ROOT)!r}).resolve()
        assert Path(hybridnav.__file__).is_relative_to(site), hybridnav.__file__
        paths = [Path(p or ".").resolve() for p in sys.path]
        assert root not in paths, sys.path  # (a .venv inside the clone may be: it holds the dependencies)
        assert [p for p in paths if (p / "hybridnav").is_dir()] == [site], sys.path  # the wheel's only
        assert shipped_dir("conf") == site / "hybridnav/_data/conf"
        assert shipped_dir("models") == site / "hybridnav/_data/models"
        env = gym.make("hybridnav/GridNav-v0", overrides=["map.pool_size=4", *{SMALL_MAP!r}])
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(4)
        assert obs.shape == (6, 15, 15)
        cfg = hybridnav.compose(["env=static"])
        assert cfg.env.name == "static"
        td = hybridnav.make_env(["map.pool_size=4", *{SMALL_MAP!r}], num_envs=2).reset()
        assert td["observation"].shape == (2, 6, 15, 15)
        policy, config = hybridnav.load_pretrained("hybrid")
        assert config["model"]["name"] == "mlp"
        try:
            hybridnav.load_pretrained("nope")
        except ValueError as err:
            assert "available: " in str(err) and "hybrid" in str(err), err
        else:
            raise AssertionError("an unknown name loaded")
        print("ok", sorted(hybridnav.pretrained_names()))
        """
    )
    proc = installed.run("-c", code)
    _check(proc)
    assert f"ok {pretrained_names()}" in proc.stdout


def test_hybridnav_eval_runs_a_shipped_model_by_name_with_a_multirun(installed):
    proc = installed.run(
        installed.script("hybridnav-eval"),
        "-m",
        "policy=ppo",
        "checkpoint=hybrid,hybrid_shielded",
        "eval.episodes=3",
        "eval.num_envs=3",
        "eval.progress=false",
        "map=random",  # the models trained on the map mixture, whose map sizes exceed a 10 x 10 canvas
        *SMALL_MAP,
        "hydra.sweep.dir=sweep",
    )
    _check(proc)
    results = sorted((installed.cwd / "sweep").glob("*/eval.json"))
    assert len(results) == 2
    for path, name in zip(results, ["hybrid", "hybrid_shielded"], strict=True):
        result = json.loads(path.read_text())
        assert result["episodes"] == 3
        assert Path(result["checkpoint"]) == installed.site / "hybridnav" / "_data" / "models" / f"{name}.pt"


def test_hybridnav_train_runs_one_tiny_batch(installed):
    proc = installed.run(
        installed.script("hybridnav-train"),
        *SMALL_MAP,
        "map.pool_size=8",
        "train.num_envs=16",
        "train.frames_per_batch=256",
        "train.total_frames=256",
        "algo.minibatch_size=128",
        "train.eval_every=0",
        "train.eval_episodes=2",
        "train.num_threads=1",
        "train.progress=lines",
        "hydra.run.dir=run",
    )
    _check(proc)
    run = installed.cwd / "run"
    assert (run / "checkpoints" / "last.pt").is_file() and (run / ".hydra" / "config.yaml").is_file()
    assert list(run.glob("**/events.out.tfevents.*"))
