"""A small imitation of ``field_replan`` in the mixture worlds, to compare how a recurrent student is fitted.

Three DAgger rounds of 50k states (128 envs, four passes a round, the rate annealed along a cosine) in the
mixture worlds of ``+experiment=hybrid`` (0.5 % moving obstacles, the static mask, the goal's distance
field as guidance), then a greedy evaluation on 128 other mixture worlds (seed 777). One thread, seed 0.
Prints one line per variant: name, the last fit's accuracy, the last round's rollout success, the greedy
success, the seconds it took::

    python results/diagnosis/recurrent_fit/compare.py mlp --hidden 384
    python results/diagnosis/recurrent_fit/compare.py gru --order shuffled --length 1

Each line is also appended to ``results/diagnosis/recurrent_fit/compare.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from hybridnav.compose import compose
from hybridnav.models import MLP
from hybridnav.models.actors import greedy_policy
from hybridnav.models.recurrent import RecurrentNetworks
from hybridnav.rollout.policies import LearnedPolicy
from hybridnav.rollout.runner import EvaluationSet
from hybridnav.training import run_settings
from hybridnav.training.imitation import ImitationSettings, warm_start

WORLD = [
    "map=mix",
    "env.dynamic_density=0.005",
    "env.action_mask=static",
    "guidance.replan=true",
    "guidance.field=true",
    "map.pool_size=256",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", choices=["mlp", "gru"])
    parser.add_argument("--hidden", type=int, default=384)
    parser.add_argument("--memory", type=int, default=128)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--length", type=int, default=32, help="imitation.sequence_length")
    parser.add_argument("--order", choices=["shuffled", "rows"], default="shuffled")
    parser.add_argument("--skip", action="store_true", help="model.skip")
    args = parser.parse_args()
    torch.set_num_threads(1)
    world = run_settings(compose(WORLD)).world
    torch.manual_seed(0)
    if args.model == "mlp":
        net = MLP((6, 15, 15), 5, hidden=args.hidden)
        name = f"mlp {args.hidden}"
    else:
        net = RecurrentNetworks((6, 15, 15), 5, hidden=args.hidden, memory=args.memory, skip=args.skip)
        name = f"gru {args.hidden}/{args.memory} {args.order} length {args.length} lr {args.lr:g}"
        name += " skip" if args.skip else ""
    settings = ImitationSettings(
        rounds=3, frames_per_round=50_000, epochs=4, num_envs=128, lr=args.lr, lr_schedule="cosine",
        sequence_order=args.order, sequence_length=args.length,
    )  # fmt: skip
    tick = time.perf_counter()
    stats = warm_start(net, "field_replan", settings, world, seed=0, device=torch.device("cpu"))
    policy = greedy_policy(net) if args.model == "mlp" else LearnedPolicy(greedy_policy(net), "gru")
    success = EvaluationSet(world, 128, seed=777).run(policy).metrics()["success_rate"]
    row = {
        "variant": name,
        "accuracy": round(stats["imitation/accuracy"], 3),
        "rollout_success": round(stats["imitation/rollout_success_rate"], 3),
        "greedy_success": success,
        "seconds": round(time.perf_counter() - tick),
    }
    print(json.dumps(row))
    with open(Path(__file__).with_name("compare.jsonl"), "a") as f:
        f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
