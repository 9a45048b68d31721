"""Decision cost: decisions per second of the learned planner, ``astar_replan`` and ``fov_replan``.

A decision is one env's action for one step. Each policy drives its own batch of ``--num-envs``
envs on random maps of each size (the default densities: 20 % static cells, 1 % moving obstacles),
all three on the same seeded worlds; only the wall time of the policy's ``act()`` is counted, not the
env step nor the resets. The learned planner is a shipped checkpoint (``--checkpoint``, loaded by
:func:`hybridnav.evaluation.load_learned_policy`, greedy), run on the env config it was trained with
and the map size of the row; the classical policies run on the same envs.

The policies and sizes take turns: ``--rounds`` rounds, each of ``--steps`` steps of every policy at
every size, so background load falls on all of them alike. A row reports the median over the rounds
of decisions/s (and the slowest and fastest round) and the ratio learned / ``astar_replan``.

    python benchmarks/decision_cost.py                                   # 50, 100, 200, 256 a side
    python benchmarks/decision_cost.py --sizes 50 256 --rounds 3 --steps 10 --num-envs 64 --json cost.json
    python benchmarks/decision_cost.py --escape-after 40   # also the learned planner in the escape wrapper
    python benchmarks/decision_cost.py --escape-after 40 --escape-cycle 20   # with the cycle escape too
    python benchmarks/decision_cost.py --escape-after 40 --escape-cycle 20 --symmetry dihedral

``--escape-after N`` adds a fourth policy, the learned planner wrapped in the frozen-obstacle escape
(:class:`hybridnav.rollout.escape.FrozenEscape`, ``eval.escape_after=N``), on its own envs: its rate
against the learned planner's is what the wrapper's bookkeeping (and any escape it drives) costs.
``--escape-cycle M`` turns the wrapper's cycle escape on too (``eval.escape_cycle=M``). ``--symmetry G``
averages the learned planner's scores over the views of ``G`` (``eval.symmetry``: ``flips`` or ``dihedral``),
in the ``learned`` column and inside the escape alike.

Torch runs on ``--threads`` threads (1 by default). A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from hybridnav.compose import compose
from hybridnav.config import EnvSettings, world_settings
from hybridnav.env.grid_env import GridNavEnv
from hybridnav.evaluation import load_learned_policy
from hybridnav.evaluation.settings import merge_env_config
from hybridnav.rollout.escape import FrozenEscape
from hybridnav.rollout.policies import AStarReplan, FovReplanPolicy, Policy

ROOT = Path(__file__).resolve().parents[1]
SEED = 424242  # worlds no shipped model trained on


def make_env(size: int, stored: dict[str, Any], num_envs: int) -> GridNavEnv:
    """``num_envs`` envs on random ``size`` x ``size`` maps with the default densities (whatever map and
    traffic the checkpoint trained on; the rest of its env config, ``stored``, stays), seeded
    :data:`SEED`."""
    density = EnvSettings.dynamic_density
    overrides = ["map=random", f"map.height={size}", f"map.width={size}", f"env.dynamic_density={density}"]
    composed = OmegaConf.to_container(compose(overrides, config_name="eval"), resolve=True)
    resolved = merge_env_config(composed, stored, overrides)  # type: ignore[arg-type]
    resolved["seed"] = SEED
    resolved["map"] = {**resolved["map"], "pool_size": num_envs, "pool_reuse": 1000, "prefetch": False}
    return GridNavEnv(world_settings(resolved), num_envs=num_envs, device="cpu")


class Runner:
    """One policy on its own batch of envs; :meth:`run` steps it and returns the ``act()`` seconds."""

    def __init__(self, policy: Policy, env: GridNavEnv) -> None:
        self.policy, self.env = policy, env
        self.td = env.reset()
        policy.reset(env, torch.arange(env.num_envs))
        self.active = torch.ones(env.num_envs, dtype=torch.bool)

    def run(self, steps: int) -> float:
        spent = 0.0
        for _ in range(steps):
            t0 = time.perf_counter()
            action = self.policy.act(self.env, self.td, self.active)
            spent += time.perf_counter() - t0
            self.td.set("action", action)
            out, self.td = self.env.step_and_maybe_reset(self.td)
            done = out["next", "done"].reshape(-1)
            if bool(done.any()):  # those envs now hold a new episode
                self.policy.reset(self.env, done.nonzero().squeeze(1))
        return spent


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200, 256], help="cells a side")
    parser.add_argument("--num-envs", type=int, default=16, help="envs per policy and size")
    parser.add_argument("--steps", type=int, default=30, help="steps per policy, size and round")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--checkpoint", default=str(ROOT / "models" / "hybrid.pt"), help="learned planner")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", default=None, help="also write the raw figures to this file")
    parser.add_argument(
        "--escape-after", type=int, default=None, help="also time the learned planner with the escape"
    )
    parser.add_argument("--escape-steps", type=int, default=6, help="steps of each escape")
    parser.add_argument(
        "--escape-cycle", type=int, default=None, help="with --escape-after: the cycle escape too"
    )
    parser.add_argument(
        "--symmetry", choices=("flips", "dihedral"), default=None, help="the learned planner's views"
    )
    args = parser.parse_args(argv)
    if args.escape_after is not None and (args.escape_after < 1 or args.escape_steps < 1):
        got = f"{args.escape_after} and {args.escape_steps}"
        parser.error(f"--escape-after and --escape-steps must be >= 1, got {got}")
    if args.escape_cycle is not None and (args.escape_after is None or args.escape_cycle < 2):
        parser.error(f"--escape-cycle needs --escape-after and must be >= 2, got {args.escape_cycle}")
    torch.set_num_threads(args.threads)

    learned, ckpt = load_learned_policy(args.checkpoint, "ppo", "cpu", symmetry=args.symmetry)
    stored = ckpt["config"]
    names: tuple[str, ...] = ("learned", "astar_replan", "fov_replan")
    if args.escape_after is not None:
        names += ("learned_escape",)
    runners: dict[tuple[int, str], Runner] = {}
    for size in args.sizes:
        policies: dict[str, Policy] = {
            "learned": learned,
            "astar_replan": AStarReplan(),
            "fov_replan": FovReplanPolicy(),
        }
        if args.escape_after is not None:  # one wrapper per size: it keeps per-env counters
            policies["learned_escape"] = FrozenEscape(
                learned, args.escape_after, args.escape_steps, args.escape_cycle
            )
        for name in names:
            runners[(size, name)] = Runner(policies[name], make_env(size, stored, args.num_envs))
            runners[(size, name)].run(2)  # warm-up: compilation, first touch of the arrays
    rates: dict[tuple[int, str], list[float]] = {key: [] for key in runners}
    for r in range(args.rounds):
        for size in args.sizes:
            for name in names:
                spent = runners[(size, name)].run(args.steps)
                rates[(size, name)].append(args.steps * args.num_envs / spent)
        print(f"round {r + 1}/{args.rounds} done", flush=True)

    rows = []
    for size in args.sizes:
        row: dict[str, Any] = {"size": size}
        for name in names:
            got = rates[(size, name)]
            row[name] = {"median": statistics.median(got), "min": min(got), "max": max(got)}
        row["ratio_learned_astar_replan"] = row["learned"]["median"] / row["astar_replan"]["median"]
        if "learned_escape" in row:
            row["ratio_escape_learned"] = row["learned_escape"]["median"] / row["learned"]["median"]
        rows.append(row)
    head = "| map | learned (decisions/s) | astar_replan | fov_replan |"
    head += " learned + escape |" if "learned_escape" in names else ""
    head += " learned / astar_replan |"
    views = f" ({args.symmetry} views)" if args.symmetry else ""
    runs = f"{args.num_envs} envs, {args.rounds} rounds x {args.steps} steps"
    print(f"\n{Path(args.checkpoint).name}{views}, {runs}")
    print(head + "\n|---|" + "---:|" * (len(names) + 1))
    for row in rows:
        cells = [f"{row[n]['median']:,.0f} ({row[n]['min']:,.0f}-{row[n]['max']:,.0f})" for n in names]
        s = row["size"]
        print(f"| {s} x {s} | " + " | ".join(cells) + f" | {row['ratio_learned_astar_replan']:.1f}x |")
    result = {
        "checkpoint": args.checkpoint,
        "num_envs": args.num_envs,
        "steps": args.steps,
        "rounds": args.rounds,
        "threads": args.threads,
        "escape_after": args.escape_after,
        "escape_steps": args.escape_steps if args.escape_after is not None else None,
        "escape_cycle": args.escape_cycle,
        "symmetry": args.symmetry,
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "torch": torch.__version__,
        },
        "rows": rows,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
