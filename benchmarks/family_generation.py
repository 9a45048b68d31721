"""World generation per map family against the random family, side by side in one process.

Times ``generate_worlds`` (maps, start/goal, A* guidance, every obstacle's A* route) for each family's
default settings on the same canvas, with the same number of moving obstacles, rounds interleaved so
that the machine's load falls on every family alike. Prints microseconds per world and the ratio to
``map=random``.

    python benchmarks/family_generation.py [--worlds 512] [--rounds 5] [--workers 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hybridnav.compose import compose
from hybridnav.config import world_settings
from hybridnav.maps.families import map_sampler
from hybridnav.worlds import generate_worlds

FAMILIES = ("random", "maze", "rooms", "warehouse", "mix")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=512)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--size", type=int, default=50, help="canvas side (map.height = map.width)")
    parser.add_argument("--dynamic-density", type=float, default=0.01)
    args = parser.parse_args()
    torch.set_num_threads(1)
    jobs = {}
    for fam in FAMILIES:
        m = world_settings(compose([f"map={fam}", f"map.height={args.size}", f"map.width={args.size}"])).map
        k = int(round(args.dynamic_density * args.size * args.size))
        jobs[fam] = (m, map_sampler(m), k)
    times: dict[str, list[float]] = {f: [] for f in FAMILIES}
    for r in range(args.rounds + 1):  # round 0 compiles and warms up
        for fam, (m, sampler, k) in jobs.items():
            gen = torch.Generator().manual_seed(r)
            t0 = time.perf_counter()
            generate_worlds(
                args.worlds,
                k,
                gen,
                height=m.height,
                width=m.width,
                density=m.static_density if sampler is None else 0.0,
                sampler=sampler,
                workers=args.workers,
            )
            if r:
                times[fam].append((time.perf_counter() - t0) / args.worlds * 1e6)
    base = statistics.median(times["random"])
    print(
        f"{args.size}x{args.size} canvas, {args.worlds} worlds a call, {args.workers} worker(s), "
        f"median of {args.rounds} interleaved rounds"
    )
    print(f"{'family':<10} {'us/world':>9} {'x random':>9}")
    for fam in FAMILIES:
        med = statistics.median(times[fam])
        print(f"{fam:<10} {med:9.1f} {med / base:9.2f}")


if __name__ == "__main__":
    main()
