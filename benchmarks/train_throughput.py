"""End-to-end training throughput at the paper's defaults (``env=dynamic guidance=on``, 50x50 maps, the
paper's MLP, PPO with 4 epochs per batch): frames/s of collection, of the update, and overall, and the
update's achieved GFLOP/s against a plain matmul of the same shapes on the same machine.

    python benchmarks/train_throughput.py                     # paper defaults, torch's thread count
    python benchmarks/train_throughput.py --threads 1         # one intra-op thread
    python benchmarks/train_throughput.py train.precision=bf16  # the large products in bfloat16
    python benchmarks/train_throughput.py --batches 20 train.num_envs=128 algo.minibatch_size=2048

Extra ``key=value`` arguments are Hydra overrides of ``conf/config.yaml``. This is a benchmark, not a
test: nothing is asserted; the target on a 2-core CPU is 6,000 frames/s end to end (5M frames in under
15 minutes).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector

from hybridnav.config import obs_shape
from hybridnav.env import GridNavEnv
from hybridnav.models import action_spec
from hybridnav.training.algorithms import build_algorithm
from hybridnav.training.config import run_settings
from hybridnav.training.episode_stats import EpisodeTracker

CONF = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "conf"))
TARGET_FPS = 6000


def linear_flops(batch: int, dims: list[int], input_grad: bool) -> tuple[int, int]:
    """(forward, backward) FLOPs of a Linear stack ``dims[0] -> dims[1] -> ...`` on ``batch`` rows.

    Backward = weight gradients for every layer + input gradients for every layer but the first (the
    observation needs no gradient), each 2 * batch * in * out.
    """
    fwd = sum(2 * batch * i * o for i, o in zip(dims[:-1], dims[1:], strict=True))
    bwd = fwd + sum(2 * batch * i * o for i, o in list(zip(dims[:-1], dims[1:], strict=True))[1:])
    if input_grad:
        bwd += 2 * batch * dims[0] * dims[1]
    return fwd, bwd


def matmul_gflops(
    m: int,
    k: int,
    n: int,
    seconds: float = 1.0,
    dtype: torch.dtype = torch.float32,
    device: torch.device | None = None,
) -> float:
    """Achieved GFLOP/s of ``(m, k) @ (k, n)`` in ``dtype`` on ``device``, the update's dominant shape."""
    a, b = torch.randn(m, k, dtype=dtype, device=device), torch.randn(k, n, dtype=dtype, device=device)
    for _ in range(3):
        a @ b
    cuda = a.device.type == "cuda"
    if cuda:
        torch.cuda.synchronize(a.device)
    reps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        a @ b
        reps += 1
        if cuda and reps % 50 == 0:
            torch.cuda.synchronize(a.device)
    if cuda:
        torch.cuda.synchronize(a.device)
    return 2 * m * k * n * reps / (time.perf_counter() - start) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", type=int, default=10, help="timed batches (after one warm-up)")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. train.num_envs=128")
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=CONF, version_base=None):
        cfg = compose("config", overrides=["env=dynamic", "guidance=on", "algo=ppo", *args.overrides])
    s = run_settings(cfg)
    t, a = s.train, s.algo
    torch.manual_seed(s.seed)
    shape = obs_shape(s.world)
    device = torch.device(t.device)  # train.device=cuda: env, policy and update on the GPU
    algo = build_algorithm(s, shape, action_spec(device), device)
    env = GridNavEnv(s.world, num_envs=t.num_envs, device=device)
    collector = Collector(
        env,
        algo.policy,
        frames_per_batch=t.frames_per_batch,
        total_frames=-1,
        auto_register_policy_transforms=False,
        track_traj_ids=False,
        return_same_td=True,
    )
    tracker = EpisodeTracker()
    it = iter(collector)

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    def one_batch() -> tuple[float, float, int]:
        start = time.perf_counter()
        batch = next(it)
        sync()
        mid = time.perf_counter()
        tracker.update(batch)
        algo.update(batch)
        sync()
        # rows the critic ran on before the minibatches (set_state_values): every observation, plus the
        # next observations at episode ends and at the batch's last step
        done = batch.get(("next", "done")).reshape(batch.shape)
        critic_rows = batch.numel() + int(done[..., :-1].sum()) + done[..., -1].numel()
        return mid - start, time.perf_counter() - mid, critic_rows

    one_batch()  # warm-up: allocations, lazy storage
    collect = update = 0.0
    critic_rows = 0
    for _ in range(args.batches):
        c, u, rows = one_batch()
        collect += c
        update += u
        critic_rows += rows
    collector.shutdown()
    frames = args.batches * t.frames_per_batch

    in_features = shape[0] * shape[1] * shape[2]
    h = s.model.hidden
    mb = a.minibatch_size
    af, ab = linear_flops(mb, [in_features, h, 5], input_grad=False)
    cf, cb = linear_flops(mb, [in_features, h, 1], input_grad=False)
    per_update = a.epochs * (t.frames_per_batch // mb) * (af + ab + cf + cb)
    # GAE's critic pass, on the rows it really ran on
    gae = linear_flops(critic_rows, [in_features, h, 1], input_grad=False)[0]
    achieved = (per_update * args.batches + gae) / update / 1e9
    peak = matmul_gflops(mb, in_features, h, device=device)
    peak_bf16 = matmul_gflops(mb, in_features, h, dtype=torch.bfloat16, device=device)

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch threads "
          f"{torch.get_num_threads()}, torch {torch.__version__}")  # fmt: skip
    if device.type == "cuda":
        print(f"device: {torch.cuda.get_device_name(device)}")
    print(
        f"config: env={s.world.env.name} guidance={s.world.guidance.name} map {s.world.map.height}x"
        f"{s.world.map.width} num_envs={t.num_envs} frames_per_batch={t.frames_per_batch} "
        f"epochs={a.epochs} minibatch={mb} model={s.model.name}({in_features}->{h}->5) "
        f"precision={t.precision}"
    )
    print(f"frames timed: {frames} ({args.batches} batches)")
    print(f"collection: {frames / collect:10,.0f} frames/s")
    print(f"update:     {frames / update:10,.0f} frames/s")
    print(f"overall:    {frames / (collect + update):10,.0f} frames/s (target {TARGET_FPS:,})")
    if s.model.name == "mlp":  # the FLOP count above is the MLP's
        print(
            f"update GFLOP/s: {achieved:.1f} achieved vs {peak:.1f} for a plain ({mb}x{in_features}) @ "
            f"({in_features}x{h}) float32 matmul ({100 * achieved / peak:.0f}%)"
        )
        print(
            f"                ({peak_bf16:.1f} for the same matmul in bfloat16: "
            f"{100 * achieved / peak_bf16:.0f}%)"
        )
    print(f"5M frames at this rate: {5e6 / (frames / (collect + update)) / 60:.1f} min")


if __name__ == "__main__":
    main()
