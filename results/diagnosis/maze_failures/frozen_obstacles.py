"""Why a classical planner fails on a map family's worlds: obstacles that never move near where it stops.

Runs ``policy`` (default ``astar_replan``) greedy on the family's evaluation worlds, the same episodes as
``python eval.py policy=<policy> map=<family> eval.seed=<seed> eval.episodes=<n> eval.pool_size=<n>
env.dynamic_density=0.01`` (32 envs, eval.py's default), and for every failed episode counts the moving
obstacles that stood on one cell for the last ``--window`` steps, with their Manhattan distance to the
robot's last cell. A blocked obstacle waits with probability ``p_wait`` (0.9) and otherwise reverses, so
one that stays put for 1000 steps is stuck for good: it stands at an end of its route (where a reversal
turns straight back) and the cell it wants stays taken, by another obstacle stuck the same way (the two
want each other's cells; they show up as a pair) or by the robot. Writes a JSON report next to this file.

    python results/diagnosis/maze_failures/frozen_obstacles.py --family maze --seed 12345
    python results/diagnosis/maze_failures/frozen_obstacles.py --family movingai \
        --path data/movingai/maze-32-32-2.map --episodes 100
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import hybridnav
from hybridnav.config import world_settings
from hybridnav.rollout.policies import AStarReplan, FieldReplanPolicy, FovReplanPolicy
from hybridnav.rollout.runner import EvaluationSet

POLICIES = {"astar_replan": AStarReplan, "fov_replan": FovReplanPolicy, "field_replan": FieldReplanPolicy}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="maze", help="a map family, or movingai (with --path)")
    ap.add_argument("--path", default=None, help="the .map file of map=movingai")
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--policy", choices=sorted(POLICIES), default="astar_replan")
    ap.add_argument("--window", type=int, default=1000, help="steps an obstacle must stand still")
    ap.add_argument("--near", type=int, default=4, help="distance to the robot that counts as beside it")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    overrides = [f"map={args.family}", "env.dynamic_density=0.01", f"eval.seed={args.seed}"]
    if args.path is not None:
        overrides.append(f"map.path={args.path}")
    world = world_settings(hybridnav.compose(overrides, config_name="eval"))
    worlds = EvaluationSet(world, args.episodes, args.seed, num_envs=min(32, args.episodes))
    result = worlds.run(POLICIES[args.policy](), record=args.episodes)
    failures = []
    for rec, trace in zip(result.records, result.traces, strict=True):
        if rec.success:
            continue
        last = trace.obstacles[-args.window :]  # (T, K, 2)
        still = (
            (last == last[0]).all(axis=(0, 2)) if rec.steps >= args.window else np.zeros(last.shape[1], bool)
        )
        dist = sorted(int(d) for d in np.abs(last[0, still] - trace.robot[-1]).sum(1))
        failures.append({"episode": rec.episode, "outcome": rec.outcome, "frozen_distances": dist})
    beside = [f for f in failures if any(d <= args.near for d in f["frozen_distances"])]
    report = {
        "command": "python results/diagnosis/maze_failures/frozen_obstacles.py "
        f"--family {args.family} --seed {args.seed} --episodes {args.episodes} --policy {args.policy}"
        + ("" if args.path is None else f" --path {args.path}"),
        "episodes": args.episodes,
        "failures": len(failures),
        "failures_beside_frozen_obstacles": len(beside),
        "window": args.window,
        "near": args.near,
        "episodes_failed": failures,
    }
    name = args.family if args.path is None else Path(args.path).stem
    out = args.out or Path(__file__).with_name(f"{name}_{args.seed}_{args.policy}.json")
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"{args.policy} on {args.family} (seed {args.seed}): {len(failures)} of {args.episodes} failed, "
        f"{len(beside)} with an obstacle frozen for {args.window} steps within {args.near} cells ({out})"
    )


if __name__ == "__main__":
    main()
