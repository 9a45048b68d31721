"""Collection and end-to-end frames/s against the number of workers: ``collector=distributed`` with 1 and
2 workers, side by side with ``collector=single`` and ``multi`` in the same run.

Each case trains PPO (``train.py``'s trainer, in its own subprocess) for ``--batches`` batches of
``--frames-per-batch`` frames on the paper's env (``env=dynamic guidance=on``, 50 x 50) with
``--envs`` envs in all, split evenly over the workers, then reads the trainer's per-batch TensorBoard
scalars: ``time/collect_fps`` (frames / the time spent waiting for the batch), ``time/update_fps``
(frames / the update's time) and ``train/fps`` (frames / both). The first batch (start-up) is
dropped; the median of the rest is reported.

    python benchmarks/distributed_scaling.py                      # the table (a few minutes)
    python benchmarks/distributed_scaling.py --batches 4 --json scaling.json
    python benchmarks/distributed_scaling.py --override train.device=cuda   # a CUDA learner

A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

ROOT = Path(__file__).resolve().parents[1]
CASES = [  # (name, collector, workers)
    ("single", "single", 1),
    ("multi, 2 workers", "multi", 2),
    ("distributed, 1 worker", "distributed", 1),
    ("distributed, 2 workers", "distributed", 2),
]


def run_case(collector: str, workers: int, args: argparse.Namespace, run_dir: Path) -> dict[str, float]:
    overrides = [
        f"train.collector={collector}",
        f"train.num_workers={workers}",
        f"train.num_envs={args.envs // workers}",
        f"train.frames_per_batch={args.frames_per_batch}",
        f"train.total_frames={args.frames_per_batch * args.batches}",
        "train.eval_every=0",
        "train.eval_episodes=16",
        "train.eval_image=false",
        "train.checkpoint_every=0",
        f"train.num_threads={args.threads}",
        "train.progress=lines",
        f"hydra.run.dir={run_dir}",
        *args.override,
    ]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "train.py", *overrides], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{collector} x {workers} failed:\n{proc.stderr[-3000:]}")
    ea = EventAccumulator(str(run_dir))
    ea.Reload()

    def median(tag: str) -> float:
        return statistics.median(e.value for e in ea.Scalars(tag)[1:])  # without the first batch

    return {
        "collect_fps": median("time/collect_fps"),
        "update_fps": median("time/update_fps"),
        "train_fps": median("train/fps"),
        "wall_s": wall,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", type=int, default=6, help="batches per case (the first one is dropped)")
    p.add_argument("--frames-per-batch", type=int, default=4096)
    p.add_argument("--envs", type=int, default=128, help="envs in all, split over the workers")
    p.add_argument("--threads", type=int, default=1, help="train.num_threads of the trainer")
    p.add_argument("--override", action="append", default=[], help="extra Hydra override, repeatable")
    p.add_argument("--json", type=Path, default=None, help="write the raw figures here")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, collector, workers in CASES:
            res = run_case(collector, workers, args, Path(tmp) / name.replace(" ", "_").replace(",", ""))
            res.update(name=name, workers=workers)
            rows.append(res)
            print(f"{name}: {res['train_fps']:,.0f} frames/s end to end", flush=True)
    machine = f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    print(
        f"\nmachine: {machine}; {args.envs} envs, {args.frames_per_batch} frames per batch, "
        f"overrides {args.override}"
    )
    print(
        "| collector | workers | collection frames/s | per worker | update frames/s "
        "| end-to-end frames/s | wall (s) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        per = r["collect_fps"] / r["workers"]
        print(
            f"| {r['name']} | {r['workers']} | {r['collect_fps']:,.0f} | {per:,.0f} | "
            f"{r['update_fps']:,.0f} | {r['train_fps']:,.0f} | {r['wall_s']:.0f} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
