"""The single Gymnasium env against POGEMA's single-agent env, side by side in one run.

Both envs come from ``gymnasium.make`` on the same map size and static density (50 x 50, 20 %; ours
also has its 1 % moving obstacles, FOV 15 with 3 frames; POGEMA one agent, ``obs_radius`` 7, so the
same 15 x 15 window), each with its own episode rules (ours: a collision or the goal ends an episode,
step limit H * W; POGEMA: the step limit, 64 by default, and also with our limit of 2500, which
shows its step without the cost of its resets). Measured:

* **stepping**: uniformly random actions, reset when an episode ends; steps/s and episodes/s. The two
  envs take turns (``--rounds`` rounds of ``--seconds`` each), so background load hits both alike;
  the median round is reported;
* **reset**: ms per ``reset()`` (ours: the next world of the pool, pool regeneration included on
  average; POGEMA: a fresh map);
* **SB3 PPO** (stable-baselines3 2.1.0, ``MlpPolicy``) through ``gymnasium.make`` on a ``DummyVecEnv``
  of ``--sb3-envs`` envs, the same PPO arguments for both: frames/s of the training loop (collection
  and updates, from after SB3's first seeded reset) and of the whole ``learn()`` call. Our seeded
  reset draws a fresh pool of ``map.pool_size`` worlds per env: set-up time, not loop time.

    python benchmarks/single_env.py                        # the full comparison (a few minutes)
    python benchmarks/single_env.py --rounds 1 --sb3-frames 8192   # quick
    python benchmarks/single_env.py --json single_env.json

Torch runs on one thread (``torch.set_num_threads(1)``) for both. Needs ``pip install -e ".[dev]"``
(pogema, gymnasium, stable-baselines3). A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
import warnings
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

import hybridnav.gym  # noqa: F401  (registers hybridnav/GridNav-v0)

SIZE, DENSITY = 50, 0.2


def make_ours(overrides: list[str]) -> gymnasium.Env:
    return gymnasium.make(
        "hybridnav/GridNav-v0",
        overrides=[f"map.height={SIZE}", f"map.width={SIZE}", f"map.static_density={DENSITY}", *overrides],
    )


def make_pogema(max_episode_steps: int = 64) -> gymnasium.Env:
    """POGEMA's single-agent env (``Pogema-v0``), with POGEMA's default step limit unless given."""
    import pogema  # noqa: F401  (registers Pogema-v0)
    from pogema import GridConfig

    config = GridConfig(
        num_agents=1, size=SIZE, density=DENSITY, obs_radius=7, max_episode_steps=max_episode_steps
    )
    return gymnasium.make("Pogema-v0", grid_config=config)


def make_pogema_long() -> gymnasium.Env:
    """POGEMA with our step limit (H * W = 2500): its step without the cost of its frequent resets."""
    return make_pogema(SIZE * SIZE)


def stepping(env: gymnasium.Env, seconds: float, rng: np.random.Generator) -> dict[str, float]:
    """Random actions for ``seconds``, resetting at each episode's end."""
    steps = episodes = 0
    t0 = time.perf_counter()
    while True:
        for _ in range(100):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
            steps += 1
            if terminated or truncated:
                env.reset()
                episodes += 1
        if time.perf_counter() - t0 > seconds:
            break
    dt = time.perf_counter() - t0
    return {
        "steps_per_s": steps / dt,
        "episodes_per_s": episodes / dt,
        "steps_per_episode": steps / max(episodes, 1),
    }


def reset_ms(env: gymnasium.Env, seconds: float) -> float:
    """ms per ``reset()``, over as many resets as fit in ``seconds`` (at least 5)."""
    count, t0 = 0, time.perf_counter()
    while count < 5 or time.perf_counter() - t0 < seconds:
        env.reset()
        count += 1
    return (time.perf_counter() - t0) / count * 1e3


def sb3_rate(make: Any, n_envs: int, frames: int, seed: int) -> dict[str, float]:
    """SB3 PPO for ``frames``: frames/s of its training loop (from after its first reset, which
    seeds every env) and of the whole ``learn()`` call."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    class LoopStart(BaseCallback):
        def _on_training_start(self) -> None:
            self.start = time.perf_counter()  # after SB3's set-up and first (seeded) reset

        def _on_step(self) -> bool:
            return True

    venv = DummyVecEnv([make] * n_envs)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=256, n_epochs=4, seed=seed, device="cpu")
    mark = LoopStart()
    t0 = time.perf_counter()
    model.learn(total_timesteps=frames, callback=mark)
    end = time.perf_counter()
    venv.close()
    n = model.num_timesteps
    return {
        "frames": n,
        "loop_frames_per_s": n / (end - mark.start),
        "learn_frames_per_s": n / (end - t0),
        "setup_s": mark.start - t0,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=3.0, help="stepping time per env per round")
    p.add_argument("--rounds", type=int, default=5, help="rounds of stepping, the envs taking turns")
    p.add_argument("--reset-seconds", type=float, default=3.0, help="time spent timing resets per env")
    p.add_argument("--sb3-frames", type=int, default=32768, help="SB3 PPO frames per env (0: skip)")
    p.add_argument("--sb3-envs", type=int, default=8, help="envs in SB3's DummyVecEnv")
    p.add_argument("--override", action="append", default=[], help="Hydra override of ours, repeatable")
    p.add_argument("--json", type=Path, default=None, help="write the raw figures here")
    args = p.parse_args()
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", message=".*Box observation space is an image")

    makers = {
        "hybridnav": lambda: make_ours(args.override),
        "pogema": make_pogema,
        "pogema, 2500-step limit": make_pogema_long,
    }
    envs = {name: make() for name, make in makers.items()}
    for env in envs.values():  # warm-up: our first reset generates the pool and loads the kernel
        env.reset(seed=0)
        stepping(env, 0.5, np.random.default_rng(0))
    rounds: dict[str, list[dict[str, float]]] = {name: [] for name in envs}
    for r in range(args.rounds):
        for name, env in envs.items():
            rounds[name].append(stepping(env, args.seconds, np.random.default_rng(r)))
    res: dict[str, Any] = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.python_version()}"
    }
    for name, env in envs.items():
        med = statistics.median(x["steps_per_s"] for x in rounds[name])
        res[name] = {
            "steps_per_s": med,
            "steps_per_s_rounds": [x["steps_per_s"] for x in rounds[name]],
            "episodes_per_s": statistics.median(x["episodes_per_s"] for x in rounds[name]),
            "steps_per_episode": statistics.median(x["steps_per_episode"] for x in rounds[name]),
            "reset_ms": reset_ms(env, args.reset_seconds),
        }
        env.close()
    if args.sb3_frames:
        for name, make in makers.items():
            res[name]["sb3"] = sb3_rate(make, args.sb3_envs, args.sb3_frames, 0)

    print(f"machine: {res['machine']}; torch threads 1; overrides of ours: {args.override or 'none'}")
    cols = ["env", "steps/s (random)", "per round", "episodes/s", "steps/episode", "reset (ms)"]
    cols += ["SB3 loop frames/s", "SB3 learn() frames/s"]
    print("| " + " | ".join(cols) + " |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for name in envs:
        x = res[name]
        per = ", ".join(f"{v:,.0f}" for v in x["steps_per_s_rounds"])
        sb3 = (
            f"{x['sb3']['loop_frames_per_s']:,.0f} | {x['sb3']['learn_frames_per_s']:,.0f}"
            if "sb3" in x
            else "- | -"
        )
        print(
            f"| {name} | {x['steps_per_s']:,.0f} | {per} | {x['episodes_per_s']:,.0f} | "
            f"{x['steps_per_episode']:.1f} | {x['reset_ms']:.3f} | {sb3} |"
        )
    for peer in list(makers)[1:]:
        line = f"ours / {peer}: steps/s {res['hybridnav']['steps_per_s'] / res[peer]['steps_per_s']:.2f}x"
        line += f", reset time {res['hybridnav']['reset_ms'] / res[peer]['reset_ms']:.3f}x"
        if args.sb3_frames:
            for what in ("loop", "learn"):
                sb3 = (
                    res["hybridnav"]["sb3"][f"{what}_frames_per_s"] / res[peer]["sb3"][f"{what}_frames_per_s"]
                )
                line += f", SB3 {what} frames/s {sb3:.2f}x"
        print(line)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
