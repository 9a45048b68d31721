"""Export a training checkpoint as a model file for evaluation and deployment.

    python -m hybridnav.training.export outputs/<run>/checkpoints/best.pt models/hybrid.pt

The model file keeps what :func:`hybridnav.training.load_policy` and ``eval.py`` need (the actor's
weights, the config it was trained under, the frame count, the observation shape) and drops what only
training needs (critic, optimizer state, RNG state), so it is a few hundred KB to a few MB. It is
written atomically and loads with ``torch.load(weights_only=True)``. A model file cannot be resumed
from; keep the full checkpoint for that.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybridnav.checkpoint import load_checkpoint, network_from_checkpoint, save_checkpoint

KEPT = (
    "format",
    "algo",
    "model",
    "config",
    "frames",
    "batches",
    "best_eval_success",
    "obs_shape",
    "num_actions",
)


def export_model(src: str | Path, dst: str | Path) -> dict[str, Any]:
    """Write the evaluation subset of checkpoint ``src`` to ``dst``; returns the written payload.

    Raises:
        FileNotFoundError / ValueError: ``src`` is missing, not a checkpoint, or its stored network
            does not match its config (checked by rebuilding it before anything is written).
    """
    payload = load_checkpoint(src)
    network_from_checkpoint(payload, src)  # refuse to export a file eval.py could not load
    model = {k: payload[k] for k in KEPT if k in payload}
    model["exported_from"] = str(src)
    save_checkpoint(dst, model)
    return model


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("src", help="a checkpoint written by train.py")
    parser.add_argument("dst", help="the model file to write")
    args = parser.parse_args(argv)
    export_model(args.src, args.dst)
    print(f"wrote {args.dst} ({Path(args.dst).stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
