"""Learning curves from TensorBoard event files: eval success vs frames for several training runs.

    python -m hybridnav.evaluation.curves --out docs/figures/learning_curves.png \\
        "static=runs/static" "hybrid (paper)=runs/hybrid_paper" ...

Each ``label=dir`` names a run directory (or any folder holding its ``events.out.tfevents.*`` files);
the scalar ``eval/success_rate`` (logged by training's greedy evaluation) is drawn against the frame
count. The points are also written next to the figure as CSV (``<out>.csv``: label, frames, value).
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Sequence
from pathlib import Path

from hybridnav.files import write_atomic

TAG = "eval/success_rate"


def read_scalars(run_dir: str | Path, tag: str = TAG) -> list[tuple[int, float]]:
    """(step, value) pairs of ``tag`` from the event files under ``run_dir``, sorted by step (the last
    value wins for a repeated step, e.g. after a resume)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = Path(run_dir)
    files = sorted(run_dir.rglob("events.out.tfevents.*"))
    if not files:
        raise FileNotFoundError(f"no TensorBoard event files under {run_dir}")
    points: dict[int, float] = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            for event in acc.Scalars(tag):
                points[int(event.step)] = float(event.value)
    if not points:
        raise ValueError(f"{run_dir}: no '{tag}' scalars in its event files")
    return sorted(points.items())


def plot_curves(runs: dict[str, list[tuple[int, float]]], out: str | Path, title: str = "") -> Path:
    """Draw one line per run (success in %, frames in millions); written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for label, points in runs.items():
        ax.plot([s / 1e6 for s, _ in points], [100 * v for _, v in points], marker="o", ms=3, label=label)
    ax.set_xlabel("training frames (millions)")
    ax.set_ylabel("greedy eval success (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    try:
        write_atomic(out, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)

    def write_csv(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["label", "frames", TAG])
            for label, points in runs.items():
                writer.writerows([label, s, v] for s, v in points)

    write_atomic(out.with_suffix(".csv"), write_csv)
    return out


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="+", help="label=run_dir")
    parser.add_argument("--out", required=True, help="PNG path")
    parser.add_argument("--title", default="")
    args = parser.parse_args(argv)
    runs = {}
    for item in args.runs:
        label, sep, path = item.partition("=")
        if not sep:
            parser.error(f"expected label=run_dir, got {item!r}")
        runs[label] = read_scalars(path)
    print(plot_curves(runs, args.out, args.title))


if __name__ == "__main__":
    main()
