"""Environment throughput: hybridnav's batched env against POGEMA, side by side.

Measures, at the paper's defaults (``env=dynamic guidance=on``: 50 x 50, 20 % static, 1 % moving
obstacles, FOV 15, stack 3), with uniformly random actions and auto-reset
(``EnvBase.step_and_maybe_reset``):

* frames/s over ``--num-envs`` (each size in a fresh subprocess, so peak memory is its own),
* time per reset (a full reset of all N worlds) and the bulk world-generation cost per world,
* peak resident memory,

and in the same run POGEMA (PyPI ``pogema``; one agent, size 50, density 0.2, obs_radius 7, random
actions, reset when done) as the peer.

    python benchmarks/env_throughput.py                       # full table (a few minutes)
    python benchmarks/env_throughput.py --num-envs 1 1024     # quick
    python benchmarks/env_throughput.py --json results.json   # also write the raw figures
    python benchmarks/env_throughput.py --device cuda --num-envs 1024 4096 16384 --skip-generation
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure_hybridnav(
    num_envs: int, seconds: float, overrides: list[str], threads: int | None, device: str = "cpu"
) -> dict:
    import torch
    from hydra import compose, initialize_config_dir

    from hybridnav.env import make_env
    from hybridnav.worlds import generate_worlds

    if threads:
        torch.set_num_threads(threads)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=overrides)
    t0 = time.perf_counter()
    env = make_env(cfg, num_envs=num_envs, device=device)
    build_s = time.perf_counter() - t0

    gen = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    generate_worlds(256, env.num_obstacles, gen, height=env.height, width=env.width, density=0.2)
    gen_ms_per_world = (time.perf_counter() - t0) / 256 * 1e3

    resets = 5
    t0 = time.perf_counter()
    for _ in range(resets):
        td = env.reset()
    reset_ms = (time.perf_counter() - t0) / resets * 1e3

    actions = [torch.randint(0, 5, (num_envs,), generator=gen).to(device) for _ in range(64)]
    for i in range(20):  # warm-up
        td["action"] = actions[i % 64]
        _, td = env.step_and_maybe_reset(td)
    steps, episodes, t0 = 0, 0, time.perf_counter()
    while True:
        td["action"] = actions[steps % 64]
        out, td = env.step_and_maybe_reset(td)
        episodes += int(out["next", "done"].sum())
        steps += 1
        if steps % 10 == 0 and time.perf_counter() - t0 > seconds:
            break
    dt = time.perf_counter() - t0
    return {
        "num_envs": num_envs,
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if str(device).startswith("cuda") else "cpu",
        "frames_per_s": steps * num_envs / dt,
        "ms_per_step": dt / steps * 1e3,
        "episodes_per_s": episodes / dt,
        "reset_ms": reset_ms,
        "world_gen_ms": gen_ms_per_world,
        "build_s": build_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "pool_generations": env.pool_generation,
    }


GEN_CASES = {  # name: (map, K moving obstacles = round(0.01 * H * W)), at the paper's densities
    "random 50x50": ("random", 50, 25),
    "random 100x100": ("random", 100, 100),
    "movingai 256x256": ("tiled", 256, 655),
}


def measure_generation(case: str, count: int, reps: int) -> dict:
    """CPU ms per world (one thread) of generating ``count`` worlds of ``case``: the median of ``reps``
    calls after one warm-up call of the same size (compilation, first-touch page faults of the arrays;
    a pool generates worlds call after call, so the steady state is what the env pays)."""
    import numpy as np
    import torch

    from hybridnav.maps import load_movingai
    from hybridnav.worlds import generate_worlds

    torch.set_num_threads(1)
    kind, size, k = GEN_CASES[case]
    kwargs: dict = {"height": size, "width": size, "density": 0.2}
    if kind == "tiled":  # no 256x256 MovingAI map ships with the repo: a real 64x64 one tiled 4 x 4
        tile = load_movingai(ROOT / "data" / "movingai" / "random-64-64-20.map")
        kwargs = {"fixed_map": np.tile(tile, (4, 4))}
    gen = torch.Generator().manual_seed(0)
    generate_worlds(count, k, gen, **kwargs)  # compile / warm up
    walls, cpus = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        generate_worlds(count, k, gen, **kwargs)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    wall, cpu = float(np.median(walls)), float(np.median(cpus))
    return {"case": case, "worlds": count, "reps": reps,
            "cpu_ms_per_world": cpu / count * 1e3, "wall_ms_per_world": wall / count * 1e3}  # fmt: skip


def generation_table(args: argparse.Namespace) -> list[dict]:
    rows = []
    for case in GEN_CASES:
        count = 1024 if "50x50" in case else (256 if "100" in case else 16)
        row = run_child(f"gen:{case}:{count}:5", args)
        rows.append(row)
        print(f"{case:18s} {row['cpu_ms_per_world']:.3f} ms/world", flush=True)
    return rows


def measure_pogema(seconds: float) -> dict:
    import numpy as np
    from pogema import GridConfig, pogema_v0

    env = pogema_v0(grid_config=GridConfig(num_agents=1, size=50, density=0.2, obs_radius=7, seed=0))
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(20):
        env.reset()
    reset_ms = (time.perf_counter() - t0) / 20 * 1e3
    steps, episodes, t0 = 0, 0, time.perf_counter()
    while True:
        _, _, term, trunc, _ = env.step([int(rng.integers(5))])
        steps += 1
        if all(term) or all(trunc):
            env.reset()
            episodes += 1
        if steps % 100 == 0 and time.perf_counter() - t0 > seconds:
            break
    dt = time.perf_counter() - t0
    return {
        "num_envs": 1,
        "frames_per_s": steps / dt,
        "ms_per_step": dt / steps * 1e3,
        "episodes_per_s": episodes / dt,
        "reset_ms": reset_ms,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def child(args: argparse.Namespace) -> None:
    if args.child == "pogema":
        res = measure_pogema(args.seconds)
    elif args.child.startswith("gen:"):
        _, case, count, reps = args.child.split(":")
        res = measure_generation(case, int(count), int(reps))
    else:
        res = measure_hybridnav(int(args.child), args.seconds, args.override, args.threads, args.device)
    print("RESULT " + json.dumps(res))


def run_child(what: str, args: argparse.Namespace) -> dict:
    cmd = [sys.executable, __file__, "--child", what, "--seconds", str(args.seconds), "--device", args.device]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    for o in args.override:
        cmd += ["--override", o]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"benchmark child {what} failed:\n{out.stderr[-3000:]}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[1, 16, 64, 256, 1024, 4096])
    p.add_argument("--seconds", type=float, default=8.0, help="timed stepping per measurement")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    p.add_argument("--override", action="append", default=[], help="extra Hydra override, repeatable")
    p.add_argument("--json", type=Path, default=None, help="write the raw results here")
    p.add_argument("--fixed-pool", action="store_true", help="also step a fixed pool (no world generation)")
    p.add_argument("--generation", action="store_true", help="only the world-generation table")
    p.add_argument("--skip-generation", action="store_true", help="no world-generation table")
    p.add_argument("--device", default="cpu", help="device of the env: cpu, cuda, cuda:N (default cpu)")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args)
        return

    gen_rows = [] if args.skip_generation and not args.generation else generation_table(args)
    if args.generation:
        if args.json:
            args.json.write_text(json.dumps({"generation": gen_rows}, indent=2))
        return
    peer = run_child("pogema", args)
    rows = []
    for n in args.num_envs:
        res = run_child(str(n), args)
        res["vs_pogema"] = res["frames_per_s"] / peer["frames_per_s"]
        res["pool"] = "fresh"
        rows.append(res)
        print(
            f"num_envs={n:5d}  {res['frames_per_s']:>11,.0f} frames/s  ({res['vs_pogema']:.1f}x POGEMA)",
            flush=True,
        )
    if args.fixed_pool:  # the step alone: one pool of map.pool_size worlds replayed, never regenerated
        fixed = argparse.Namespace(**{**vars(args), "override": [*args.override, "map.pool_reuse=1000000"]})
        for n in args.num_envs:
            res = run_child(str(n), fixed)
            res["vs_pogema"] = res["frames_per_s"] / peer["frames_per_s"]
            res["pool"] = "fixed"
            rows.append(res)
            print(f"num_envs={n:5d}  {res['frames_per_s']:>11,.0f} frames/s  (fixed pool)", flush=True)

    py = f"{platform.python_implementation()} {platform.python_version()}"
    machine = f"{platform.machine()}, {os.cpu_count()} CPUs, {py}"
    where = rows[0]["device_name"] if rows else "cpu"
    print(
        f"\nMachine: {machine}; env on {args.device} ({where}); "
        f"overrides: {args.override or 'paper defaults'}\n"
    )
    cols = [
        "env",
        "pool",
        "num_envs",
        "frames/s",
        "x POGEMA",
        "ms/step",
        "full reset (ms)",
        "world gen (ms/world)",
    ]
    print("| " + " | ".join([*cols, "peak RSS (MB)"]) + " |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    print(
        f"| POGEMA 1.4 (1 agent) | fresh | 1 | {peer['frames_per_s']:,.0f} | 1.0 | "
        f"{peer['ms_per_step']:.3f} | "
        f"{peer['reset_ms']:.2f} | - | {peer['peak_rss_mb']:.0f} |"
    )
    for r in rows:
        print(
            f"| hybridnav | {r['pool']} | {r['num_envs']} | {r['frames_per_s']:,.0f} | "
            f"{r['vs_pogema']:.1f} | "
            f"{r['ms_per_step']:.3f} | "
            f"{r['reset_ms']:.2f} | {r['world_gen_ms']:.2f} | {r['peak_rss_mb']:.0f} |"
        )
    if args.json:
        out = {"machine": machine, "generation": gen_rows, "pogema": peer, "hybridnav": rows}
        args.json.write_text(json.dumps(out, indent=2))
    if not gen_rows:
        return
    print("\n| worlds | CPU ms/world (1 thread) |")
    print("|---|---:|")
    for r in gen_rows:
        print(f"| {r['case']} | {r['cpu_ms_per_world']:.3f} |")


if __name__ == "__main__":
    main()
