"""How far a stopped-and-resumed run ends from the uninterrupted one: the largest weight difference.

    python benchmarks/resume_exactness.py                                  # PPO, collector=single
    python benchmarks/resume_exactness.py --repeat train.collector=multi train.num_envs=16

Runs ``train.py`` three times in a scratch directory: straight for ``--batches`` batches; for half of them;
then resumed from that run's ``last.pt`` (``train.resume=PATH``, a new run directory) to the full count.
``--repeat`` adds a second straight run, to compare run-to-run reproducibility. Prints the largest
absolute difference of any actor / critic (PPO) or Q-network (DQN) weight. The base setup is 20 x 20
maps, 32 envs, 2048-frame batches, ``seed=3``, ``train.num_threads=1``; extra ``key=value`` arguments
are Hydra overrides on top. This is a benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
BASE = [
    "map.height=20",
    "map.width=20",
    "train.num_envs=32",
    "train.frames_per_batch=2048",
    "seed=3",
    "train.num_threads=1",
    "train.progress=lines",
]


def train(run_dir: Path, *overrides: str) -> Path:
    cmd = [sys.executable, str(ROOT / "train.py"), *overrides, f"hydra.run.dir={run_dir}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"train.py failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return run_dir / "checkpoints" / "last.pt"


def max_difference(a: Path, b: Path) -> float:
    ca, cb = (torch.load(p, weights_only=True, map_location="cpu") for p in (a, b))
    nets = [n for n in ("model", "critic") if n in ca]
    return max((ca[n][k].float() - cb[n][k].float()).abs().max().item() for n in nets for k in ca[n])


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--batches", type=int, default=4, help="batches of the uninterrupted run (even)")
    parser.add_argument("--repeat", action="store_true", help="also compare two uninterrupted runs")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides on top of the base setup")
    args = parser.parse_args()
    frames = 2048 * args.batches  # BASE's train.frames_per_batch
    config = [*BASE, *args.overrides]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        straight = train(tmp / "straight", *config, f"train.total_frames={frames}")
        stopped = train(tmp / "stopped", *config, f"train.total_frames={frames // 2}")
        resumed = train(tmp / "resumed", *config, f"train.total_frames={frames}", f"train.resume={stopped}")
        print(f"overrides: {' '.join(config)}")
        print(f"straight vs resumed after {args.batches // 2} batches: {max_difference(straight, resumed)}")
        if args.repeat:
            again = train(tmp / "again", *config, f"train.total_frames={frames}")
            print(f"straight vs straight: {max_difference(straight, again)}")


if __name__ == "__main__":
    main()
