"""``train.collector=distributed``: collection on worker processes or machines through torch.distributed.

The collector is TorchRL's :class:`~torchrl.collectors.distributed.DistributedCollector` in lockstep
(``sync=True``, ``update_after_each_batch=True``): before every batch the trainer sends the policy's
weights to every worker, each worker collects ``frames_per_batch / num_workers`` frames with its own
batched :class:`~hybridnav.env.GridNavEnv` (``train.num_envs`` envs, seeded ``seed + i`` as with
``collector=multi``) and sends them back; the trainer stacks them into one batch. So every batch
comes from the current policy, as with ``collector=multi``, and a seed gives the same batches.

``train.distributed_launcher`` starts the workers: ``mp``, as local processes. They reach the trainer
on ``localhost:train.distributed_port`` (a free port when null), over ``train.distributed_backend``
(``gloo``).
"""

from __future__ import annotations

import multiprocessing
import signal
import socket
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.collectors.distributed import DistributedCollector

from hybridnav.config import WorldSettings
from hybridnav.env import GridNavEnv
from hybridnav.training.config import RunSettings
from hybridnav.worlds import Worlds


class WorkerEnv:
    """Builds a worker's env (picklable: the launcher sends it to the worker).

    In a worker process it first makes the worker ignore ``stop_signals`` (the trainer handles them,
    then shuts the workers down) and seeds the worker's torch generator with ``policy_seed``, which
    the policy's action sampling draws from, and gives it ``threads`` torch threads (None: torch's
    default), as ``train.num_threads`` gives the trainer. In the trainer's own process (TorchRL builds
    one env there to learn the batch layout) it only builds the env.
    """

    def __init__(
        self,
        world: WorldSettings,
        num_envs: int,
        device: str,
        worlds: Worlds | None,
        policy_seed: int,
        stop_signals: Sequence[int],
        threads: int | None = None,
    ) -> None:
        self.world, self.num_envs, self.device, self.worlds = world, num_envs, device, worlds
        self.policy_seed = policy_seed
        self.stop_signals = tuple(int(s) for s in stop_signals)
        self.threads = threads

    def __call__(self) -> GridNavEnv:
        if multiprocessing.parent_process() is not None:  # a worker
            for sig in self.stop_signals:
                signal.signal(sig, signal.SIG_IGN)
            torch.manual_seed(self.policy_seed)
            if self.threads is not None:
                torch.set_num_threads(self.threads)
        return GridNavEnv(self.world, num_envs=self.num_envs, device=self.device, worlds=self.worlds)


def merge_workers(batch: Any) -> Any:
    """(W, N, T) -> (W * N, T): the workers' envs as one env batch, as ``MultiSyncCollector(cat_results=0)``
    gives it."""
    return batch.reshape(-1, batch.shape[-1])


def free_port() -> int:
    """A TCP port nobody listens on now (for ``train.distributed_port: null``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("", 0))
        return int(s.getsockname()[1])


def make_distributed_collector(
    settings: RunSettings,
    policy: Any,
    env_seed: int,
    device: torch.device,
    total_frames: int,
    stop_signals: Sequence[int],
    worlds: Worlds | None = None,
) -> DistributedCollector:
    """The lockstep distributed collector of ``total_frames`` frames (whole batches); its workers
    ignore ``stop_signals``."""
    t = settings.train
    factories = [
        WorkerEnv(
            replace(settings.world, seed=env_seed + i),
            t.num_envs,
            str(device),
            worlds,
            env_seed + i,
            stop_signals,
            t.num_threads,
        )
        for i in range(t.num_workers)
    ]
    return DistributedCollector(
        factories,
        policy,
        frames_per_batch=t.frames_per_batch,
        total_frames=total_frames,
        device=device,
        collector_class=Collector,
        sync=True,
        update_after_each_batch=True,
        postproc=merge_workers,
        launcher=t.distributed_launcher,
        backend=t.distributed_backend,
        tcp_port=t.distributed_port if t.distributed_port is not None else free_port(),
    )
