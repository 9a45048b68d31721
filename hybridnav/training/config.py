"""Validated settings of a training run: :func:`run_settings` turns the composed ``conf/config.yaml`` into
:class:`RunSettings`.

The settings dataclasses (``train``, ``algo``, ``model``, ``logger``, ``imitation``) are part of the config
tree's schema in :mod:`hybridnav.config` (keys and types: Hydra enforces it while composing, and
:func:`~hybridnav.config.typed` applies it again to the composed dict); they are re-exported here. This module
adds what a schema cannot say: ranges, cross-field rules, the device, and the names of algorithms, networks,
experts and loggers. Every bad value raises ``ValueError`` naming the dotted key and the value before any map
is generated or any process starts.
"""

from __future__ import annotations

import importlib.util
import ipaddress
import shutil
import socket
from dataclasses import dataclass, field, replace
from typing import Any

from hybridnav.config import (
    ALGORITHMS,
    IMITATION_LR_SCHEDULES,
    IMITATION_SEQUENCE_ORDERS,
    IMITATION_TIES,
    LOGGERS,
    MODEL_SCHEMAS,
    PPO_NAMES,
    RECURRENT_CELLS,
    WANDB_MODES,
    CNNSettings,
    CSVSettings,
    DQNSettings,
    ImitationSettings,
    LoggerSettings,
    MLPSettings,
    ModelSettings,
    PPOSettings,
    RecurrentSettings,
    SubmititSettings,
    TensorboardSettings,
    TrainSettings,
    WandbSettings,
    WorldSettings,
    check_at_least,
    check_choice,
    check_device,
    check_number,
    config_node,
    fail,
    typed,
    world_settings,
)
from hybridnav.experts import EXPERTS
from hybridnav.models.precision import PRECISIONS
from hybridnav.models.symmetry import GROUPS
from hybridnav.training.imitation import check_storable
from hybridnav.training.optim import OPTIMIZERS

COLLECTORS = ("single", "multi", "distributed")
#: how collector=distributed starts its workers: local processes, or one submitit job each
DISTRIBUTED_LAUNCHERS = ("mp", "submitit")
DISTRIBUTED_BACKENDS = ("gloo",)  # torch.distributed backends that move CPU batches
SUBMITIT_CLUSTERS = ("slurm", "local")  # where train.distributed_launcher=submitit runs the worker jobs
PROGRESS = ("auto", "bar", "lines")
CRITIC_LOSSES = ("l2", "smooth_l1", "l1")

__all__ = [
    "CNNSettings",
    "CSVSettings",
    "DQNSettings",
    "ImitationSettings",
    "LoggerSettings",
    "MLPSettings",
    "ModelSettings",
    "PPOSettings",
    "RecurrentSettings",
    "RunSettings",
    "SubmititSettings",
    "TensorboardSettings",
    "TrainSettings",
    "WandbSettings",
    "check_device",
    "run_settings",
]


@dataclass(frozen=True)
class RunSettings:
    """Everything a training run needs, validated."""

    world: WorldSettings
    train: TrainSettings
    algo: PPOSettings | DQNSettings
    model: ModelSettings
    logger: LoggerSettings
    imitation: ImitationSettings = field(default_factory=ImitationSettings)

    @property
    def seed(self) -> int:
        return self.world.seed


def _check_train(t: TrainSettings) -> None:
    for key in ("total_frames", "num_envs", "frames_per_batch", "num_workers", "eval_episodes"):
        check_at_least(f"train.{key}", getattr(t, key), 1)
    for key in ("eval_every", "checkpoint_every", "log_every", "eval_seed_offset"):
        check_at_least(f"train.{key}", getattr(t, key), 0)
    check_at_least("train.num_threads", t.num_threads, 1, allow_none=True)
    check_choice("train.collector", t.collector, COLLECTORS)
    check_choice("train.progress", t.progress, PROGRESS)
    check_device("train.device", t.device)
    check_choice("train.precision", t.precision, PRECISIONS)
    if t.collector == "distributed":
        _check_distributed(t)
    workers = t.collector in ("multi", "distributed")
    envs = t.num_envs * (t.num_workers if workers else 1)
    if t.frames_per_batch % envs:
        who = "train.num_envs * train.num_workers" if workers else "train.num_envs"
        raise ValueError(
            f"config key 'train.frames_per_batch' ({t.frames_per_batch}) must be a multiple of {who} ({envs})"
        )
    if t.total_frames < t.frames_per_batch:
        raise ValueError(
            f"config key 'train.total_frames' ({t.total_frames}) is below one batch "
            f"(train.frames_per_batch = {t.frames_per_batch}); raise it or shrink the batch"
        )
    if t.imitation is not None:
        check_choice("train.imitation", t.imitation, EXPERTS)
        if t.init_from is not None:
            raise ValueError(
                f"config keys 'train.imitation' ({t.imitation!r}) and 'train.init_from' ({t.init_from!r}) "
                "both choose the starting networks; set one of them to null"
            )


def _check_distributed(t: TrainSettings) -> None:
    """``collector=distributed``: a known launcher and backend, torch.distributed, the submitit jobs'
    settings, and an address and port the trainer can listen on."""
    check_choice("train.distributed_launcher", t.distributed_launcher, DISTRIBUTED_LAUNCHERS)
    check_choice("train.distributed_backend", t.distributed_backend, DISTRIBUTED_BACKENDS)
    import torch.distributed

    if not torch.distributed.is_available():
        raise ValueError(
            "config key 'train.collector' (distributed): this torch build has no torch.distributed"
        )
    if t.distributed_port is not None:
        check_number("train.distributed_port", t.distributed_port, 1, 65535)
    if t.distributed_launcher == "mp" and t.distributed_address is not None:
        raise ValueError(
            f"config key 'train.distributed_address' ({t.distributed_address!r}) is for "
            "train.distributed_launcher=submitit; the mp workers reach the trainer on localhost"
        )
    if t.distributed_launcher == "submitit":
        _check_submitit(t.submitit)
    address = trainer_address(t)
    if t.distributed_launcher == "submitit" and t.submitit.cluster == "slurm":
        # a loopback address given explicitly is a bad value; one read off the host name is reported
        # after sbatch's absence, which is what a run off the cluster meets first
        if t.distributed_address is not None:
            _check_reachable(t, address)
        if not shutil.which("sbatch"):
            raise ValueError(
                "config key 'train.submitit.cluster' is 'slurm' but Slurm's sbatch is not on PATH here: run "
                "on a Slurm login or compute node, or use train.submitit.cluster=local"
            )
        _check_reachable(t, address)
    _check_listen("train.distributed_address", t.distributed_address, address, 0)
    if t.distributed_port is not None:
        _check_listen("train.distributed_port", t.distributed_port, address, t.distributed_port)


def _check_listen(key: str, value: Any, address: str, port: int) -> None:
    """The trainer can listen on ``address:port`` (0: on some port of ``address``); else an error
    naming ``key``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((address, port))
        except OSError as err:
            where = f"{address}:{port}" if port else address
            raise ValueError(
                f"config key '{key}' ({value!r}): the trainer cannot listen on {where} "
                f"({err.strerror or err})"
            ) from None


def trainer_address(t: TrainSettings) -> str:
    """The IPv4 address the workers of ``collector=distributed`` reach the trainer on: 127.0.0.1
    (localhost) for ``mp``; for ``submitit``, ``train.distributed_address`` or, when null, this host's
    address from its host name (as TorchRL's submitit launcher finds it). Raises ``ValueError`` naming
    ``train.distributed_address`` when the name does not resolve."""
    if t.distributed_launcher == "mp":
        return "127.0.0.1"
    name = t.distributed_address if t.distributed_address is not None else socket.gethostname()
    try:
        return socket.gethostbyname(name)
    except OSError as err:
        what = "" if t.distributed_address is not None else f" (null: this host's name {name!r})"
        raise ValueError(
            f"config key 'train.distributed_address' ({t.distributed_address!r}){what} does not resolve to "
            f"an address: {err.strerror or err}"
        ) from None


def _check_reachable(t: TrainSettings, address: str) -> None:
    """Slurm workers run on other machines: the trainer's ``address`` must not be a loopback one."""
    if ipaddress.ip_address(address).is_loopback:
        raise ValueError(
            f"config key 'train.distributed_address' ({t.distributed_address!r}) gives the trainer's address "
            f"{address}, a loopback address the Slurm workers on other machines cannot reach; set it to this "
            "host's address on the cluster network"
        )


def _check_submitit(s: SubmititSettings) -> None:
    """``distributed_launcher=submitit``: submitit installed and the worker jobs' settings in range."""
    if importlib.util.find_spec("submitit") is None:
        raise ValueError(
            "config key 'train.distributed_launcher' is 'submitit' but the submitit package is not "
            'installed: pip install -e ".[distributed]", or use train.distributed_launcher=mp'
        )
    check_choice("train.submitit.cluster", s.cluster, SUBMITIT_CLUSTERS)
    for key in ("partition", "account", "qos"):
        value = getattr(s, key)
        if value is not None and (not value.strip() or any(c.isspace() for c in value)):
            fail(f"train.submitit.{key}", "a name without spaces, or null", value)
    check_at_least("train.submitit.timeout_min", s.timeout_min, 1)
    check_at_least("train.submitit.cpus_per_worker", s.cpus_per_worker, 1)
    check_at_least("train.submitit.gpus_per_worker", s.gpus_per_worker, 0)
    check_number("train.submitit.mem_gb", s.mem_gb, 0.0, strict_low=True, allow_none=True)
    for name, value in s.additional_parameters.items():
        if not name or any(c.isspace() for c in name) or name.startswith("-"):
            fail("train.submitit.additional_parameters", "keyed by sbatch option names (no leading -)", name)
        if value is None:
            fail(f"train.submitit.additional_parameters.{name}", "a value", value)


def _check_ppo(a: PPOSettings, t: TrainSettings) -> None:
    check_choice("algo.optimizer", a.optimizer, OPTIMIZERS)
    check_choice("algo.critic_loss", a.critic_loss, CRITIC_LOSSES)
    check_number("algo.lr", a.lr, 0.0, strict_low=True)
    check_number("algo.gamma", a.gamma, 0.0, 1.0)
    check_number("algo.gae_lambda", a.gae_lambda, 0.0, 1.0)
    check_number("algo.clip_epsilon", a.clip_epsilon, 0.0, strict_low=True)
    check_at_least("algo.epochs", a.epochs, 1)
    check_at_least("algo.minibatch_size", a.minibatch_size, 1)
    check_number("algo.entropy_coef", a.entropy_coef, 0.0)
    check_number("algo.critic_coef", a.critic_coef, 0.0)
    check_number("algo.max_grad_norm", a.max_grad_norm, 0.0, strict_low=True, allow_none=True)
    check_number("algo.reward_scale", a.reward_scale, 0.0, strict_low=True)
    if t.frames_per_batch % a.minibatch_size:
        raise ValueError(
            f"config key 'algo.minibatch_size' ({a.minibatch_size}) must divide "
            f"train.frames_per_batch ({t.frames_per_batch})"
        )


def _check_dqn(a: DQNSettings) -> None:
    check_choice("algo.optimizer", a.optimizer, OPTIMIZERS)
    check_choice("algo.loss_function", a.loss_function, CRITIC_LOSSES)
    check_choice("algo.target_update", a.target_update, ("hard", "soft"))
    check_number("algo.lr", a.lr, 0.0, strict_low=True)
    check_number("algo.gamma", a.gamma, 0.0, 1.0)
    check_number("algo.eps_start", a.eps_start, 0.0, 1.0)
    check_number("algo.eps_end", a.eps_end, 0.0, 1.0)
    check_at_least("algo.eps_frames", a.eps_frames, 1)
    check_at_least("algo.buffer_size", a.buffer_size, 1)
    check_at_least("algo.batch_size", a.batch_size, 1)
    check_at_least("algo.updates_per_batch", a.updates_per_batch, 1)
    check_at_least("algo.learning_starts", a.learning_starts, 0)
    check_at_least("algo.target_update_interval", a.target_update_interval, 1)
    check_number("algo.tau", a.tau, 0.0, 1.0, strict_low=True)
    check_number("algo.max_grad_norm", a.max_grad_norm, 0.0, strict_low=True, allow_none=True)
    check_number("algo.reward_scale", a.reward_scale, 0.0, strict_low=True)


def _check_imitation(
    im: ImitationSettings, t: TrainSettings, algo: PPOSettings | DQNSettings, world: WorldSettings
) -> None:
    for key in ("rounds", "frames_per_round", "epochs", "minibatch_size", "num_envs", "sequence_length"):
        check_at_least(f"imitation.{key}", getattr(im, key), 1)
    check_at_least("imitation.critic_warmup_batches", im.critic_warmup_batches, 0)
    check_at_least("imitation.fit_states", im.fit_states, 1, allow_none=True)
    check_number("imitation.lr", im.lr, 0.0, strict_low=True)
    check_number("imitation.near_weight", im.near_weight, 0.0, strict_low=True)
    check_number("imitation.goal_weight", im.goal_weight, 0.0, strict_low=True)
    check_at_least("imitation.goal_radius", im.goal_radius, 1)
    half = world.fov.size // 2
    if im.goal_weight != 1.0 and im.goal_radius >= half:  # the goal test reads each cell's 4 neighbours
        fail(
            "imitation.goal_radius",
            f"<= {half - 1} with imitation.goal_weight={im.goal_weight} (fov.size={world.fov.size})",
            im.goal_radius,
        )
    check_choice("imitation.ties", im.ties, IMITATION_TIES)
    check_choice("imitation.sequence_order", im.sequence_order, IMITATION_SEQUENCE_ORDERS)
    check_choice("imitation.lr_schedule", im.lr_schedule, IMITATION_LR_SCHEDULES)
    if im.symmetry is not None:
        check_choice("imitation.symmetry", im.symmetry, GROUPS)
    if im.dynamic_density is not None and not 0.0 <= im.dynamic_density < 1.0:
        fail("imitation.dynamic_density", "in [0, 1)", im.dynamic_density)
    if t.imitation is not None and algo.name not in PPO_NAMES:
        raise ValueError(
            f"config key 'train.imitation' ({t.imitation!r}) warm-starts a PPO actor, "
            f"but algo.name is {algo.name!r}"
        )
    if t.imitation is not None:
        check_storable(world)


def _check_recurrent(
    m: RecurrentSettings, t: TrainSettings, algo: PPOSettings | DQNSettings, im: ImitationSettings
) -> None:
    """``model=gru``: PPO (from scratch or after a sequence warm start) on one collector, minibatches of
    whole env rows."""
    check_choice("model.cell", m.cell, RECURRENT_CELLS)
    check_choice("model.encoder", m.encoder, ("mlp", "cnn"))
    check_at_least("model.memory", m.memory, 1)
    if algo.name not in PPO_NAMES:
        raise ValueError(
            f"config key 'model.name' is 'gru' (a recurrent PPO policy), but algo.name is {algo.name!r}"
        )
    if t.imitation is not None:  # the sequence fit weighs every step alike and takes the expert's action
        for key, value, plain in (
            ("imitation.near_weight", im.near_weight, 1.0),
            ("imitation.goal_weight", im.goal_weight, 1.0),
            ("imitation.ties", im.ties, "first"),
            ("imitation.symmetry", im.symmetry, None),
        ):
            if value != plain:
                raise ValueError(
                    f"config key '{key}' must be {plain!r} with model.name='gru' and train.imitation "
                    f"(the recurrent warm start fits sequences of the expert's own actions), got {value!r}"
                )
    if t.collector != "single":
        raise ValueError(
            f"config key 'train.collector' must be 'single' with model.name='gru', got {t.collector!r}"
        )
    steps = t.frames_per_batch // t.num_envs  # each env's trajectory in a batch
    if isinstance(algo, PPOSettings) and algo.minibatch_size % steps:
        raise ValueError(
            f"config key 'algo.minibatch_size' ({algo.minibatch_size}) must be a multiple of the "
            f"{steps} steps per env of a batch (train.frames_per_batch / train.num_envs) with "
            "model.name='gru': its minibatches are whole env trajectories"
        )


def _check_model(m: ModelSettings) -> None:
    check_at_least("model.hidden", m.hidden, 1)
    if isinstance(m, RecurrentSettings) and m.encoder != "cnn":
        return
    if not isinstance(m, (CNNSettings, RecurrentSettings)):
        return
    if not m.channels:
        fail("model.channels", "a non-empty list for cnn", m.channels)
    for i, c in enumerate(m.channels):
        check_at_least(f"model.channels[{i}]", c, 1)
    if m.strides is None or len(m.strides) != len(m.channels):
        fail("model.strides", f"a list of one stride per model.channels entry ({len(m.channels)})", m.strides)
    for i, st in enumerate(m.strides):
        if st not in (1, 2):
            fail(f"model.strides[{i}]", "1 or 2", st)


def _logger(node: dict) -> LoggerSettings:
    name = node.get("name", "tensorboard")
    check_choice("logger.name", name, LOGGERS)
    if name == "wandb" and importlib.util.find_spec("wandb") is None:
        raise ValueError(
            "config key 'logger.name' is 'wandb' but the wandb package is not installed: "
            "pip install wandb, or use logger=tensorboard or logger=csv"
        )
    settings = typed(LOGGERS[name], "logger", node)
    if isinstance(settings, TensorboardSettings):
        check_at_least("logger.flush_secs", settings.flush_secs, 1)
    if isinstance(settings, WandbSettings):
        check_choice("logger.mode", settings.mode, WANDB_MODES)
    return settings


def run_settings(cfg: Any) -> RunSettings:
    """Validate the composed root config (env and training parts) and return typed settings.

    Raises:
        ValueError: naming the dotted key and the bad value.
        FileNotFoundError: for a missing ``map.path``.
    """
    world = world_settings(cfg)
    train = typed(TrainSettings, "train", config_node(cfg, "train"))
    train = replace(train, submitit=SubmititSettings(**train.submitit))
    _check_train(train)

    algo_node = config_node(cfg, "algo")
    name = algo_node.get("name", "ppo")
    check_choice("algo.name", name, ALGORITHMS)
    algo = typed(ALGORITHMS[name].settings, "algo", algo_node)
    if isinstance(algo, PPOSettings):
        _check_ppo(algo, train)
    else:
        _check_dqn(algo)

    model_node = config_node(cfg, "model")
    model_name = model_node.get("name", "mlp")
    check_choice("model.name", model_name, MODEL_SCHEMAS)
    model = typed(MODEL_SCHEMAS[model_name], "model", model_node)
    _check_model(model)
    logger = _logger(config_node(cfg, "logger"))
    imitation = typed(ImitationSettings, "imitation", config_node(cfg, "imitation"))
    _check_imitation(imitation, train, algo, world)
    if isinstance(model, RecurrentSettings):
        _check_recurrent(model, train, algo, imitation)
    else:  # the sequence keys shape only a recurrent student's fit: set elsewhere, they would do nothing
        plain = ImitationSettings()
        for key in ("sequence_length", "sequence_order"):
            if getattr(imitation, key) != getattr(plain, key):
                raise ValueError(
                    f"config key 'imitation.{key}' ({getattr(imitation, key)!r}) is read only with "
                    f"model.name='gru' (a recurrent student's sequence fit), but model.name is {model.name!r}"
                )
    return RunSettings(world=world, train=train, algo=algo, model=model, logger=logger, imitation=imitation)
