"""The paper's stack as the peer: stable-baselines3 PPO on the Gymnasium vector view vs our TorchRL PPO.

The paper trained with stable-baselines (PPO2); stable-baselines3 is its maintained successor. Both
learners train, in the same process one after the other, the same MLP (flatten 1350 -> 128 -> ReLU ->
5 for the actor, the same shape with 1 output for the critic, no shared layers) on the same env
(``conf/config.yaml`` with ``env=dynamic guidance=on algo=ppo model=mlp`` plus any extra overrides),
with the same PPO recipe (``conf/algo/<algo>.yaml``, mapped onto SB3's arguments and printed) and
the same frame budget. Then both greedy policies (argmax of the logits) play the same seeded
evaluation worlds through the project's episode runner (:func:`hybridnav.evaluation.run_episodes`).

    python benchmarks/sb3_peer.py                          # 1M frames each (the full comparison)
    python benchmarks/sb3_peer.py --frames 100000          # a quick check
    python benchmarks/sb3_peer.py --algo ppo_paper         # RMSprop 3e-5, raw rewards, L2 critic loss
    python benchmarks/sb3_peer.py --frames 200000 env.dynamic_density=0.02
    python benchmarks/sb3_peer.py --out results/speed/sb3_peer_bf16 train.precision=bf16  # ours in bf16

Reported per learner: frames/s of the training loop (collection + update; ours from the trainer's
per-batch timings, SB3's from rollout/train callbacks), of collection and of the update alone, and
of the whole training call (set-up included); the ratio ours / SB3; greedy eval success (Wilson 95%
interval), collision and timeout rates. Written to ``--out`` (default ``results/speed/sb3_peer/``):
``results.json``, ``results.md``, our run directory ``ours/`` (TensorBoard, checkpoints) and SB3's
model ``sb3_ppo.zip``. This is a benchmark, not a test: nothing is asserted.

Needs ``pip install -e ".[dev]"`` (stable-baselines3 2.1.0, gymnasium 0.28.1, pandas < 3).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import stable_baselines3
import torch
import torchrl
from omegaconf import OmegaConf
from stable_baselines3 import PPO as SB3PPO
from stable_baselines3.common.callbacks import BaseCallback
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensordict.nn import TensorDictModule
from torch import nn

import hybridnav
from hybridnav.config import WorldSettings
from hybridnav.env import GridNavEnv
from hybridnav.evaluation import LearnedPolicy, load_learned_policy, run_episodes, summarize
from hybridnav.gym import GridNavVectorEnv
from hybridnav.sb3 import SB3VecEnv
from hybridnav.training import train
from hybridnav.training.config import PPOSettings, RunSettings, run_settings

ROOT = Path(__file__).resolve().parents[1]
BASE_OVERRIDES = ["env=dynamic", "guidance=on", "model=mlp"]

log = logging.getLogger("sb3_peer")


# ---------------------------------------------------------------------------------------------- SB3 side
class LoopTimer(BaseCallback):
    """Collection and update seconds of SB3's loop, and a progress line every ``log_every`` frames."""

    def __init__(self, venv: SB3VecEnv, total: int, log_every: int) -> None:
        super().__init__()
        self.venv, self.total, self.log_every = venv, total, log_every
        self.collect = self.update = 0.0
        self._mark = 0.0
        self._next_line = log_every

    def _on_training_start(self) -> None:
        self._mark = time.perf_counter()  # after SB3's set-up and first reset, like ours

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self.num_timesteps > 0:
            self.update += now - self._mark
        self._mark = now

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        self.collect += now - self._mark
        self._mark = now
        if self.num_timesteps >= self._next_line:
            self._next_line += self.log_every * math.ceil(
                (self.num_timesteps - self._next_line + 1) / self.log_every
            )
            recent = self.venv.recent_successes
            succ = f"{np.mean(recent):.1%}" if recent else "-"
            fps = self.num_timesteps / max(self.collect + self.update, 1e-9)
            log.info(
                "sb3  frames %d/%d | %.0f frames/s | success (recent) %s",
                self.num_timesteps,
                self.total,
                fps,
                succ,
            )

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.update += time.perf_counter() - self._mark


class SB3Greedy(nn.Module):
    """An SB3 actor-critic policy as a torch callable: observations (N, C, S, S) -> argmax actions (N,)."""

    def __init__(self, policy: Any) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.policy._predict(obs, deterministic=True).to(torch.int64)


def sb3_kwargs(s: RunSettings) -> dict[str, Any]:
    """SB3 ``PPO`` arguments for our ``algo`` / ``model`` / ``train`` settings."""
    a: PPOSettings = s.algo  # type: ignore[assignment]
    t = s.train
    optimizer = {"adam": torch.optim.Adam, "rmsprop": torch.optim.RMSprop}[a.optimizer]
    lr: Any = a.lr
    if a.anneal_lr:

        def lr(progress_remaining: float, base: float = a.lr) -> float:  # noqa: F811
            return base * progress_remaining

    return {
        "learning_rate": lr,
        "n_steps": t.frames_per_batch // t.num_envs,
        "batch_size": a.minibatch_size,
        "n_epochs": a.epochs,
        "gamma": a.gamma,
        "gae_lambda": a.gae_lambda,
        "clip_range": a.clip_epsilon,
        "clip_range_vf": None,
        "normalize_advantage": a.normalize_advantage,
        "ent_coef": a.entropy_coef,
        "vf_coef": a.critic_coef,
        "max_grad_norm": a.max_grad_norm if a.max_grad_norm is not None else math.inf,
        "target_kl": None,
        "seed": s.seed,
        "device": s.train.device,
        "verbose": 0,
        "policy_kwargs": {
            "net_arch": {"pi": [s.model.hidden], "vf": [s.model.hidden]},
            "activation_fn": nn.ReLU,
            "ortho_init": a.ortho_init,
            "optimizer_class": optimizer,
            # our optimizers use torch's defaults; SB3 would set Adam's eps to 1e-5 unless told
            "optimizer_kwargs": {"eps": 1e-8},
        },
    }


def hyper_mapping(s: RunSettings) -> list[tuple[str, str, str, str]]:
    """(our key, our value, SB3 argument, note) rows of the recipe mapping."""
    a: PPOSettings = s.algo  # type: ignore[assignment]
    t = s.train
    k = sb3_kwargs(s)
    critic_note = "same (MSE)" if a.critic_loss == "l2" else f"DIFFERS: SB3 uses MSE, ours {a.critic_loss}"
    optimizer = k["policy_kwargs"]["optimizer_class"].__name__
    lr = f"learning_rate={a.lr:g}" + (" * progress_remaining" if a.anneal_lr else "")
    h = s.model.hidden
    return [
        ("train.num_envs", str(t.num_envs), f"n_envs={t.num_envs}", "one batched env, GridNavVectorEnv"),
        ("train.frames_per_batch", str(t.frames_per_batch), f"n_steps={k['n_steps']}", "n_steps * n_envs"),
        ("algo.minibatch_size", str(a.minibatch_size), f"batch_size={a.minibatch_size}", "same"),
        ("algo.epochs", str(a.epochs), f"n_epochs={a.epochs}", "same"),
        ("algo.optimizer", a.optimizer, f"optimizer_class={optimizer}", "eps=1e-8, torch defaults"),
        ("algo.lr", f"{a.lr:g}", lr, "same"),
        ("algo.gamma", f"{a.gamma:g}", f"gamma={a.gamma:g}", "same"),
        ("algo.gae_lambda", f"{a.gae_lambda:g}", f"gae_lambda={a.gae_lambda:g}", "same"),
        ("algo.clip_epsilon", f"{a.clip_epsilon:g}", f"clip_range={a.clip_epsilon:g}", "same; no value clip"),
        ("algo.entropy_coef", f"{a.entropy_coef:g}", f"ent_coef={a.entropy_coef:g}", "same"),
        ("algo.critic_coef", f"{a.critic_coef:g}", f"vf_coef={a.critic_coef:g}", "same"),
        ("algo.critic_loss", a.critic_loss, "(MSE, fixed)", critic_note),
        (
            "algo.normalize_advantage",
            str(a.normalize_advantage),
            f"normalize_advantage={a.normalize_advantage}",
            "per minibatch in both",
        ),
        (
            "algo.max_grad_norm",
            str(a.max_grad_norm),
            f"max_grad_norm={k['max_grad_norm']}",
            "global norm over actor + critic in both",
        ),
        ("algo.reward_scale", f"{a.reward_scale:g}", "(in SB3VecEnv)", "rewards x scale before SB3's buffer"),
        ("algo.ortho_init", str(a.ortho_init), f"ortho_init={a.ortho_init}", "same (SB3's default: True)"),
        ("algo.anneal_lr", str(a.anneal_lr), "schedule" if a.anneal_lr else "constant", "per batch in both"),
        ("model", f"mlp hidden={h}", f"net_arch=pi[{h}] vf[{h}], ReLU", "separate actor / critic in both"),
        ("truncation", "GAE bootstraps V(final obs)", "reward += gamma V(terminal_obs)", "equivalent"),
        ("seed", str(s.seed), f"seed={s.seed}", "same first pool of training worlds; nets init differently"),
    ]


def train_sb3(s: RunSettings, frames: int, log_every: int, out: Path) -> tuple[dict[str, Any], Any]:
    """Train SB3 PPO for ``frames`` frames (rounded up to whole batches, as ours); returns (stats, model)."""
    t = s.train
    tick = time.perf_counter()
    venv = SB3VecEnv(GridNavVectorEnv(t.num_envs, cfg=s.world, device=t.device), s.algo.reward_scale)
    model = SB3PPO("MlpPolicy", venv, **sb3_kwargs(s))
    timer = LoopTimer(venv, frames, log_every)
    model.learn(total_timesteps=frames, callback=timer)
    wall = time.perf_counter() - tick
    model.save(out / "sb3_ppo.zip")
    done = int(model.num_timesteps)
    recent = venv.recent_successes
    stats = _speed(done, wall, timer.collect, timer.update)
    stats["train_success_recent"] = float(np.mean(recent)) if recent else None
    stats["train_episodes"] = venv.episodes
    venv.close()
    return stats, model


# ---------------------------------------------------------------------------------------------- our side
def train_ours(cfg: Any, frames: int, log_every: int, out: Path) -> tuple[dict[str, Any], Path]:
    """Our trainer (``hybridnav.training.train``), evaluation reduced to 1 episode at the end (the shared
    evaluation below is what counts). Loop timings come from its per-batch TensorBoard scalars."""
    run_dir = out / "ours"
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a fresh run: one TensorBoard file to read back
    cfg = OmegaConf.merge(
        cfg,
        {
            "train": {
                "total_frames": frames,
                "eval_every": 0,
                "eval_episodes": 1,
                "eval_image": False,
                "checkpoint_every": 0,
                "log_every": log_every,
                "progress": "lines",
            }
        },
    )
    tick = time.perf_counter()
    result = train(cfg, run_dir)
    wall = time.perf_counter() - tick
    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    n = cfg.train.frames_per_batch
    collect = sum(n / e.value for e in acc.Scalars("time/collect_fps"))
    update = sum(n / e.value for e in acc.Scalars("time/update_fps"))
    stats = _speed(result.frames, wall, collect, update)
    succ = acc.Scalars("train/success_rate") if "train/success_rate" in acc.Tags()["scalars"] else []
    stats["train_success_last_batch"] = float(succ[-1].value) if succ else None
    return stats, result.checkpoint


def _speed(frames: int, wall: float, collect: float, update: float) -> dict[str, Any]:
    loop = collect + update
    return {
        "frames": frames,
        "wall_seconds": wall,
        "loop_seconds": loop,
        "fps_loop": frames / loop,
        "fps_collect": frames / collect,
        "fps_update": frames / update,
        "fps_wall": frames / wall,
    }


# ---------------------------------------------------------------------------------------------- shared eval
def evaluate_greedy(policy: LearnedPolicy, world: WorldSettings, episodes: int, seed: int, envs: int) -> dict:
    """Greedy episodes on ``episodes`` never-seen worlds seeded ``seed``, the same for every policy."""
    settings = dataclasses.replace(
        world, seed=seed, map=dataclasses.replace(world.map, pool_size=episodes, pool_reuse=1, prefetch=False)
    )
    env = GridNavEnv(settings, num_envs=min(envs, episodes))
    tick = time.perf_counter()
    res = run_episodes(env, policy, episodes, seed=seed)
    env.close()
    metrics = summarize(res.records, res.policy_seconds)
    keep = (
        "episodes",
        "success_rate",
        "success_rate_ci95",
        "collision_rate",
        "timeout_rate",
        "average_reward",
    )
    out = {k: metrics[k] for k in keep if k in metrics}
    out["wall_seconds"] = time.perf_counter() - tick
    return out


# ---------------------------------------------------------------------------------------------- report
def markdown(res: dict[str, Any]) -> str:
    ours, sb3 = res["ours"], res["sb3"]
    lines = [
        "# SB3 PPO peer vs our TorchRL PPO",
        "",
        f"`{res['command']}`",
        "",
        f"{res['machine']}; torch {res['versions']['torch']} ({res['torch_threads']} threads), torchrl "
        f"{res['versions']['torchrl']}, stable-baselines3 {res['versions']['stable_baselines3']}, gymnasium "
        f"{res['versions']['gymnasium']}. Config: {' '.join(res['overrides'])}; {res['frames_budget']:,} "
        f"frames each (rounded up to whole {res['frames_per_batch']}-frame batches).",
        "",
        "| | frames | loop frames/s | collect frames/s | update frames/s | wall frames/s | eval success "
        "[95% CI] | collision | timeout |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    precision = res.get("precision", "fp32")  # train.precision of ours; SB3 always runs float32
    for name, r in ((f"ours (TorchRL, {precision})", ours), ("SB3 2.1.0 (fp32)", sb3)):
        e = r.get("eval") or {}
        ci = e.get("success_rate_ci95")
        ev = f"{e['success_rate']:.1%} [{ci[0]:.1%}, {ci[1]:.1%}]" if e else "-"
        lines.append(
            f"| {name} | {r['frames']:,} | {r['fps_loop']:,.0f} | {r['fps_collect']:,.0f} | "
            f"{r['fps_update']:,.0f} | {r['fps_wall']:,.0f} | {ev} | "
            f"{e.get('collision_rate', float('nan')):.1%} | {e.get('timeout_rate', float('nan')):.1%} |"
        )
    ratio = res["ratio_ours_over_sb3"]
    lines += [
        "",
        f"Ratio ours / SB3: loop {ratio['fps_loop']:.2f}x, collection {ratio['fps_collect']:.2f}x, update "
        f"{ratio['fps_update']:.2f}x, wall {ratio['fps_wall']:.2f}x. Eval: {res['eval_episodes']} greedy "
        f"episodes on the same worlds (seed {res['eval_seed']}) for both.",
        "",
        "## Hyper-parameter mapping",
        "",
        "| ours | value | SB3 | note |",
        "|---|---|---|---|",
        *[f"| {a} | {b} | {c} | {d} |" for a, b, c, d in res["mapping"]],
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=1_000_000, help="frame budget of each learner")
    parser.add_argument("--algo", default="ppo", choices=["ppo", "ppo_paper"], help="our PPO recipe to map")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "speed" / "sb3_peer")
    parser.add_argument("--eval-episodes", type=int, default=500, help="greedy eval episodes (same worlds)")
    parser.add_argument(
        "--eval-seed", type=int, default=12345, help="seed of the eval worlds (not training's)"
    )
    parser.add_argument("--eval-envs", type=int, default=128, help="envs stepped together in the eval")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument(
        "--only", choices=["both", "ours", "sb3"], default="both", help="run one learner only"
    )
    parser.add_argument(
        "overrides", nargs="*", help="extra Hydra overrides for both, e.g. env.dynamic_density=0.02"
    )
    args = parser.parse_args()
    for key in ("frames", "eval_episodes", "eval_envs"):
        if getattr(args, key) < 1:
            parser.error(f"--{key.replace('_', '-')} must be >= 1, got {getattr(args, key)}")
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    for name in ("sb3_peer", "hybridnav.train"):
        logging.getLogger(name).setLevel(logging.INFO)
    if args.threads is not None:
        torch.set_num_threads(args.threads)

    overrides = [*BASE_OVERRIDES, f"algo={args.algo}", *args.overrides]
    try:
        cfg = hybridnav.compose(overrides)
        s = run_settings(OmegaConf.to_container(cfg, resolve=True))
    except ValueError as err:
        sys.exit(f"error: {err}")
    if s.train.frames_per_batch % s.train.num_envs:
        sys.exit(
            f"error: train.frames_per_batch ({s.train.frames_per_batch}) must be a multiple of "
            f"train.num_envs ({s.train.num_envs}) for SB3's n_steps"
        )
    log_every = max(s.train.frames_per_batch, args.frames // 10)
    args.out.mkdir(parents=True, exist_ok=True)

    mapping = hyper_mapping(s)
    print("PPO hyper-parameters, ours -> SB3:")
    for a, b, c, d in mapping:
        print(f"  {a:24s} {b:28s} -> {c:44s} {d}")
    print(f"torch threads: {torch.get_num_threads()}, frames: {args.frames:,} each, out: {args.out}")

    res: dict[str, Any] = {
        "command": "python benchmarks/sb3_peer.py " + " ".join(sys.argv[1:]),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"{platform.platform()}",
        "torch_threads": torch.get_num_threads(),
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "torchrl": torchrl.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gymnasium.__version__,
            "numpy": np.__version__,
        },
        "overrides": overrides,
        "precision": s.train.precision,
        "frames_budget": args.frames,
        "frames_per_batch": s.train.frames_per_batch,
        "eval_episodes": args.eval_episodes,
        "eval_seed": args.eval_seed,
        "mapping": mapping,
        "ours": None,
        "sb3": None,
    }
    evaluate = lambda pol: evaluate_greedy(pol, s.world, args.eval_episodes, args.eval_seed, args.eval_envs)  # noqa: E731

    if args.only in ("both", "ours"):
        log.info("ours: training %s frames with hybridnav.training.train", f"{args.frames:,}")
        ours, ckpt = train_ours(cfg, args.frames, log_every, args.out)
        log.info("ours: %.0f frames/s (loop), evaluating %d episodes", ours["fps_loop"], args.eval_episodes)
        policy, _ = load_learned_policy(str(ckpt), "ppo", "cpu")
        ours["eval"] = evaluate(policy)
        log.info("ours: eval success %.1f%%", 100 * ours["eval"]["success_rate"])
        res["ours"] = ours
    if args.only in ("both", "sb3"):
        log.info("sb3: training %s frames with stable-baselines3 PPO", f"{args.frames:,}")
        sb3, model = train_sb3(s, args.frames, log_every, args.out)
        log.info("sb3: %.0f frames/s (loop), evaluating %d episodes", sb3["fps_loop"], args.eval_episodes)
        module = TensorDictModule(SB3Greedy(model.policy), in_keys=["observation"], out_keys=["action"])
        sb3["eval"] = evaluate(LearnedPolicy(module, "sb3_ppo"))
        log.info("sb3: eval success %.1f%%", 100 * sb3["eval"]["success_rate"])
        res["sb3"] = sb3

    if res["ours"] is not None and res["sb3"] is not None:
        keys = ("fps_loop", "fps_collect", "fps_update", "fps_wall")
        res["ratio_ours_over_sb3"] = {k: res["ours"][k] / res["sb3"][k] for k in keys}
        (args.out / "results.md").write_text(markdown(res))
        print("\n" + markdown(res))
    (args.out / "results.json").write_text(json.dumps(res, indent=2, default=str))
    print(f"wrote {args.out / 'results.json'}" + (" and results.md" if "ratio_ours_over_sb3" in res else ""))


if __name__ == "__main__":
    main()
