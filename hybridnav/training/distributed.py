"""``train.collector=distributed``: collection on worker processes or machines through torch.distributed.

The collector is TorchRL's :class:`~torchrl.collectors.distributed.DistributedCollector` in lockstep
(``sync=True``, ``update_after_each_batch=True``): before every batch the trainer sends the policy's
weights to every worker, each worker collects ``frames_per_batch / num_workers`` frames with its own
batched :class:`~hybridnav.env.GridNavEnv` (``train.num_envs`` envs, seeded ``seed + i`` as with
``collector=multi``) and sends them back; the trainer stacks them into one batch. So every batch
comes from the current policy, as with ``collector=multi``, and a seed gives the same batches.

``train.distributed_launcher`` starts the workers: ``mp``, as local processes that reach the trainer
on localhost; ``submitit``, as one submitit job each (``train.submitit``: Slurm jobs, or local
processes), which reach the trainer on ``train.distributed_address`` (this host's address when null).
They talk to it over ``train.distributed_backend`` (``gloo``) on ``train.distributed_port`` (a free
port when null).
"""

from __future__ import annotations

import os
import signal
import socket
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.collectors.distributed import DistributedCollector

from hybridnav.config import SubmititSettings, WorldSettings
from hybridnav.env import GridNavEnv
from hybridnav.training.config import RunSettings, trainer_address
from hybridnav.worlds import Worlds


class WorkerEnv:
    """Builds a worker's env (picklable: the launcher sends it to the worker).

    In a worker (a torch.distributed rank above 0, however it was launched) it first makes the worker
    ignore ``stop_signals`` (the trainer handles them, then shuts the workers down), seeds the worker's
    torch generator with ``policy_seed``, which the policy's action sampling draws from, and gives it
    ``threads`` torch threads (None: torch's default), as ``train.num_threads`` gives the trainer. In
    the trainer's own process (TorchRL builds one env there to learn the batch layout) it only builds
    the env.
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
        if torch.distributed.is_initialized() and torch.distributed.get_rank() > 0:  # a worker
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


#: the worker jobs' name in the queue (``squeue``)
JOB_NAME = "hybridnav-worker"


def submitit_parameters(s: SubmititSettings) -> dict[str, Any]:
    """``train.submitit`` as submitit's ``AutoExecutor.update_parameters`` keywords: the generic ones
    (both clusters) and the ``slurm_`` ones (Slurm only). Unset (null, empty or 0 GPUs) settings are
    left out, so the cluster's defaults apply; TorchRL's own Slurm defaults are not used."""
    params = {
        "name": JOB_NAME,
        "timeout_min": s.timeout_min,
        "mem_gb": s.mem_gb,
        "slurm_partition": s.partition,
        "slurm_account": s.account,
        "slurm_qos": s.qos,
        "slurm_cpus_per_task": s.cpus_per_worker,
        "slurm_gpus_per_node": s.gpus_per_worker or None,
        "slurm_setup": list(s.setup) or None,
        "slurm_additional_parameters": dict(s.additional_parameters) or None,
    }
    return {k: v for k, v in params.items() if v is not None}


def worker_executor(s: SubmititSettings, folder: Path) -> Any:
    """The submitit executor of the worker jobs: ``s.cluster`` (``slurm`` or ``local``), their scripts,
    pickles and logs in ``folder``."""
    import submitit  # the `distributed` extra; train.distributed_launcher=submitit checked it is installed

    executor = submitit.AutoExecutor(folder=folder, cluster=s.cluster)
    executor.update_parameters(**submitit_parameters(s))
    return executor


class RunCollector(DistributedCollector):
    """TorchRL's :class:`~torchrl.collectors.distributed.DistributedCollector`, its ``submitit`` workers
    submitted through ``executor`` and pointed at the trainer's ``address``.

    TorchRL's own submitit launcher builds its executor itself (folder ``log_test`` in the working
    directory, whichever cluster submitit detects, TorchRL's fixed Slurm settings) and reads the trainer's
    address off the host name. This one submits with the run's executor and address, then lets TorchRL
    open the trainer's side, which waits until every job runs; with launcher ``mp`` it is TorchRL's
    collector unchanged. An error while submitting or opening cancels the jobs already submitted.
    """

    def __init__(self, *args: Any, executor: Any = None, address: str | None = None, **kwargs: Any) -> None:
        self._run_executor, self._run_address = executor, address
        super().__init__(*args, **kwargs)

    def _init_workers(self) -> None:
        if self.launcher != "submitit":
            super()._init_workers()
            return
        self.IPAddr = self._run_address
        os.environ["MASTER_ADDR"] = str(self.IPAddr)
        os.environ["MASTER_PORT"] = str(self.tcp_port)
        self.jobs = []
        try:
            for i in range(self.num_workers):
                self.jobs.append(self._init_worker_dist_submitit(self._run_executor, i))
            self._init_master_dist(self.num_workers + 1, self.backend)  # waits until every worker is up
        except BaseException:
            for job in self.jobs:
                job.cancel(check=False)
            raise

    def shutdown(self, timeout: float | None = None) -> None:
        """TorchRL's shutdown, after telling each worker's weight-receiver thread to stop. Without that
        message the thread waits on the store for its next instruction while the worker's shutdown
        joins it with a 5 s timeout, so every worker would take 5 s more to end."""
        if not getattr(self, "_shutdown", False):
            for scheme in (self._weight_sync_schemes or {}).values():
                scheme._send_instruction("stop")  # what the receiver thread ends on
        super().shutdown(timeout)


def make_distributed_collector(
    settings: RunSettings,
    policy: Any,
    env_seed: int,
    device: torch.device,
    total_frames: int,
    stop_signals: Sequence[int],
    worlds: Worlds | None = None,
    run_dir: Path | None = None,
) -> RunCollector:
    """The lockstep distributed collector of ``total_frames`` frames (whole batches); its workers
    ignore ``stop_signals``. With launcher ``submitit`` the jobs' files go to ``run_dir / "submitit"``."""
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
    submitit = t.distributed_launcher == "submitit"
    if submitit and run_dir is None:
        raise ValueError("train.distributed_launcher=submitit needs the run directory for its job files")
    return RunCollector(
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
        executor=worker_executor(t.submitit, Path(run_dir) / "submitit") if submitit else None,
        address=trainer_address(t) if submitit else None,
    )
