"""How well a learned planner agrees with its teacher in the states next to the goal.

Lets the checkpoint drive ``--envs`` envs of the worlds it was trained on (its stored config; seeded
``--seed``, apart from every training and evaluation seed), half greedy and half sampling from its softmax,
as a DAgger round does, while the ``field_replan`` expert labels every state. Then it compares the
checkpoint's greedy action with the label, split by how far the goal is (``GoalStates``: Manhattan moves,
in the view) and by whether a moving obstacle stands within two moves (``NearStates``), and prints the
confusion of labels and greedy actions in the states with the goal one move away. Writes a JSON report
next to this file.

    python results/diagnosis/goal_states/student_near_goal.py models/hybrid.pt
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import torch

from hybridnav.checkpoint import load_checkpoint, network_from_checkpoint
from hybridnav.config import world_settings
from hybridnav.env import GridNavEnv
from hybridnav.experts import MOVES
from hybridnav.models.actors import masked_scores
from hybridnav.training import imitation

ACTIONS = ["up", "down", "left", "right", "idle"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--states", type=int, default=200_000)
    ap.add_argument("--envs", type=int, default=256)
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    payload = load_checkpoint(args.checkpoint)
    net = network_from_checkpoint(payload, args.checkpoint).eval()
    world = replace(world_settings(payload["config"]), seed=args.seed)
    env = GridNavEnv(world, num_envs=args.envs)
    generator = torch.Generator().manual_seed(args.seed)
    steps = imitation.storage_steps(world)
    obs, label, mask, rollout = imitation._collect(env, "field_replan", net, args.states, generator, steps)
    env.close()
    with torch.no_grad():
        greedy = torch.cat(
            [
                masked_scores(
                    net(obs[i : i + 8192].float() / steps), None if mask is None else mask[i : i + 8192]
                ).argmax(-1)
                for i in range(0, label.shape[0], 8192)
            ]
        )
    hit = greedy == label
    near = imitation.NearStates.of(world, steps, 1.0).mask(obs)
    report = {"checkpoint": str(args.checkpoint), "states": int(label.shape[0]), "seed": args.seed}
    report["rollout_success"] = rollout["success_rate"]
    report["agreement_elsewhere"] = {}
    for r in (1, 2, 3, 5):
        goal = imitation.GoalStates.of(world, steps, 1.0, r).mask(obs)
        report[f"goal_within_{r}"] = {
            "share": float(goal.float().mean()),
            "agreement": float(hit[goal].float().mean()),
            "agreement_elsewhere": float(hit[~goal].float().mean()),
        }
    goal = imitation.GoalStates.of(world, steps, 1.0, 1).mask(obs)
    report["goal_within_1"]["agreement_no_obstacle_within_2"] = float(hit[goal & ~near].float().mean())
    confusion = torch.zeros(len(MOVES), len(MOVES), dtype=torch.long)
    confusion.index_put_(
        (label[goal], greedy[goal]), torch.ones(int(goal.sum()), dtype=torch.long), accumulate=True
    )
    report["goal_within_1"]["confusion_label_by_greedy"] = {
        a: dict(zip(ACTIONS, row.tolist(), strict=True)) for a, row in zip(ACTIONS, confusion, strict=True)
    }
    print(json.dumps(report, indent=2))
    out = args.out or Path(__file__).with_name(f"{args.checkpoint.stem}_{args.seed}.json")
    out.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
