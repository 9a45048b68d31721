"""Typed, validated settings for the training side of the config tree.

The groups ``algo`` (``conf/algo/``), ``model`` (``conf/model/``), ``logger`` (``conf/logger/``) and the
``train`` node of ``conf/config.yaml`` are turned into frozen dataclasses by :func:`run_settings`, which
also validates the environment part (:func:`hybridnav.config.env_settings`). Every bad value raises
``ValueError`` naming the dotted key and the value before any map is generated or any process starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch

from hybridnav.config import WorldSettings, build_section, config_node, env_settings
from hybridnav.experts import EXPERTS
from hybridnav.training.imitation import ImitationSettings

PPO_NAMES = ("ppo", "ppo_paper")
DQN_NAMES = ("dqn",)
ALGO_NAMES = PPO_NAMES + DQN_NAMES
OPTIMIZERS = ("adam", "rmsprop")
MODEL_NAMES = ("mlp", "cnn")
LOGGER_NAMES = ("tensorboard",)
COLLECTORS = ("single", "multi")
PROGRESS = ("auto", "bar", "lines")
CRITIC_LOSSES = ("l2", "smooth_l1", "l1")


@dataclass(frozen=True)
class TrainSettings:
    """``train`` node: budget, batching, device, evaluation and checkpoint cadence."""

    total_frames: int = 5_000_000  #: env steps to train for (rounded up to whole batches)
    num_envs: int = 128  #: envs stepped together in one batched env (per worker for ``multi``)
    frames_per_batch: int = 8192  #: env steps collected between updates (all workers together)
    device: str = "cpu"  #: ``cpu`` or ``cuda`` / ``cuda:N`` (env, policy and update)
    collector: str = "single"  #: ``single`` (TorchRL ``Collector``) or ``multi`` (``MultiSyncCollector``)
    num_workers: int = 2  #: processes for ``collector=multi``
    num_threads: int | None = None  #: torch intra-op threads in the trainer (None: torch's default)
    eval_every: int = 500_000  #: frames between greedy evaluations (0: only at the end)
    eval_episodes: int = 256  #: episodes (one per fixed eval world) per evaluation
    eval_seed_offset: int = 10_000  #: eval worlds use ``seed + eval_seed_offset``, disjoint from training
    eval_image: bool = True  #: log one rendered eval episode as an image (``eval/episode``)
    checkpoint_every: int = 500_000  #: frames between ``checkpoints/last.pt`` writes (0: only at the end)
    log_every: int = 100_000  #: frames between console log lines when no progress bar is shown
    progress: str = "auto"  #: ``auto`` (bar on a TTY, else log lines), ``bar`` or ``lines``
    resume: str | None = None  #: checkpoint to continue from (same experiment config required)
    imitation: str | None = None  #: expert for an imitation warm start before PPO (None: from scratch)


@dataclass(frozen=True)
class PPOSettings:
    """``algo`` group for ``ppo`` (tuned default) and ``ppo_paper`` (the paper's optimizer and step)."""

    name: str = "ppo"  #: ``ppo`` or ``ppo_paper``
    optimizer: str = "adam"  #: ``adam`` or ``rmsprop``
    lr: float = 3e-4  #: learning rate
    gamma: float = 0.99  #: discount
    gae_lambda: float = 0.95  #: GAE lambda
    clip_epsilon: float = 0.2  #: PPO ratio clip
    epochs: int = 4  #: passes over each batch
    minibatch_size: int = 1024  #: frames per gradient step
    entropy_coef: float = 0.01  #: entropy bonus weight
    critic_coef: float = 0.5  #: value loss weight
    critic_loss: str = "smooth_l1"  #: ``l2``, ``smooth_l1`` or ``l1``
    normalize_advantage: bool = True  #: standardise advantages per minibatch
    max_grad_norm: float | None = 0.5  #: gradient clipping (None: off)
    reward_scale: float = 0.01  #: rewards are multiplied by this for the loss only (logs stay raw)
    anneal_lr: bool = False  #: learning rate falls linearly from ``lr`` to 0 over the frame budget
    ortho_init: bool = False  #: orthogonal init (gain sqrt 2; output layers 0.01 actor, 1 critic)


@dataclass(frozen=True)
class DQNSettings:
    """``algo`` group for ``dqn``: the paper's epsilon-greedy / RMSprop reading, double DQN."""

    name: str = "dqn"
    optimizer: str = "rmsprop"  #: ``adam`` or ``rmsprop``
    lr: float = 3e-5  #: learning rate
    gamma: float = 0.99  #: discount
    eps_start: float = 1.0  #: initial exploration rate
    eps_end: float = 0.1  #: final exploration rate
    eps_frames: int = 500_000  #: frames over which epsilon decays linearly
    buffer_size: int = 100_000  #: replay capacity (transitions)
    batch_size: int = 256  #: transitions per gradient step
    updates_per_batch: int = 32  #: gradient steps per collected batch
    learning_starts: int = 10_000  #: frames collected before the first update
    loss_function: str = "smooth_l1"  #: TD loss: ``l2``, ``smooth_l1`` or ``l1``
    double_dqn: bool = True  #: select with the online net, evaluate with the target net
    target_update: str = "hard"  #: ``hard`` (copy every ``target_update_interval`` updates) or ``soft``
    target_update_interval: int = 1000  #: gradient steps between hard target copies
    tau: float = 0.005  #: soft update rate (target <- (1 - tau) target + tau online)
    max_grad_norm: float | None = 10.0  #: gradient clipping (None: off)
    reward_scale: float = 0.01  #: rewards are multiplied by this for the loss only (logs stay raw)


@dataclass(frozen=True)
class ModelSettings:
    """``model`` group."""

    #: ``mlp``: the paper's flatten -> Linear(hidden) -> ReLU -> Linear; ``cnn``: 3x3 convolutions first
    #: (:class:`hybridnav.models.CNN`)
    name: str = "mlp"
    hidden: int = 128  #: hidden width (the paper: 128)
    #: ``cnn`` only (null for ``mlp``): output channels of each 3x3 convolution, in order
    channels: list[int] | None = None
    #: ``cnn`` only (null for ``mlp``): stride (1 or 2) of each convolution, as many as ``channels``
    strides: list[int] | None = None


@dataclass(frozen=True)
class LoggerSettings:
    """``logger`` group."""

    name: str = "tensorboard"  #: ``tensorboard``: event files in the run directory
    flush_secs: int = 30  #: how often the event writer flushes to disk


@dataclass(frozen=True)
class RunSettings:
    """Everything a training run needs, validated."""

    world: WorldSettings
    train: TrainSettings
    algo: PPOSettings | DQNSettings
    model: ModelSettings
    logger: LoggerSettings
    imitation: ImitationSettings = ImitationSettings()

    @property
    def seed(self) -> int:
        return self.world.seed


def _int(key: str, value: Any, low: int | None = None, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"config key '{key}' must be an integer, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"config key '{key}' must be >= {low}, got {value!r}")


def _float(key: str, value: Any, low: float | None = None, high: float | None = None, **kw: Any) -> None:
    if value is None and kw.get("allow_none"):
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"config key '{key}' must be a finite number, got {value!r}")
    if low is not None and (value <= low if kw.get("strict_low") else value < low):
        raise ValueError(
            f"config key '{key}' must be {'>' if kw.get('strict_low') else '>='} {low}, got {value!r}"
        )
    if high is not None and value > high:
        raise ValueError(f"config key '{key}' must be <= {high}, got {value!r}")


def _choice(key: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"config key '{key}' must be one of {list(choices)}, got {value!r}")


def _bool(key: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"config key '{key}' must be true or false, got {value!r}")


def check_device(key: str, device: str) -> torch.device:
    """Parse ``device``; CUDA without CUDA is an error naming ``key``."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"config key '{key}' must be 'cpu' or 'cuda[:N]', got {device!r}") from err
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"config key '{key}' must be 'cpu' or 'cuda[:N]', got {device!r}")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"config key '{key}' is {device!r} but CUDA is not available on this machine")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"config key '{key}' is {device!r} but only {torch.cuda.device_count()} CUDA device(s) exist"
            )
    return dev


def _check_train(t: TrainSettings) -> None:
    for key in ("total_frames", "num_envs", "frames_per_batch", "num_workers", "eval_episodes"):
        _int(f"train.{key}", getattr(t, key), 1)
    for key in ("eval_every", "checkpoint_every", "log_every", "eval_seed_offset"):
        _int(f"train.{key}", getattr(t, key), 0)
    _int("train.num_threads", t.num_threads, 1, allow_none=True)
    _choice("train.collector", t.collector, COLLECTORS)
    _choice("train.progress", t.progress, PROGRESS)
    _bool("train.eval_image", t.eval_image)
    if not isinstance(t.device, str):
        raise ValueError(f"config key 'train.device' must be a string, got {t.device!r}")
    check_device("train.device", t.device)
    envs = t.num_envs * (t.num_workers if t.collector == "multi" else 1)
    if t.frames_per_batch % envs:
        who = "train.num_envs * train.num_workers" if t.collector == "multi" else "train.num_envs"
        raise ValueError(
            f"config key 'train.frames_per_batch' ({t.frames_per_batch}) must be a multiple of {who} ({envs})"
        )
    if t.total_frames < t.frames_per_batch:
        raise ValueError(
            f"config key 'train.total_frames' ({t.total_frames}) is below one batch "
            f"(train.frames_per_batch = {t.frames_per_batch}); raise it or shrink the batch"
        )
    if t.imitation is not None:
        _choice("train.imitation", t.imitation, EXPERTS)
    if t.resume is not None and not isinstance(t.resume, str):
        raise ValueError(f"config key 'train.resume' must be a checkpoint path or null, got {t.resume!r}")


def _check_ppo(a: PPOSettings, t: TrainSettings) -> None:
    _choice("algo.optimizer", a.optimizer, OPTIMIZERS)
    _choice("algo.critic_loss", a.critic_loss, CRITIC_LOSSES)
    _float("algo.lr", a.lr, 0.0, strict_low=True)
    _float("algo.gamma", a.gamma, 0.0, 1.0)
    _float("algo.gae_lambda", a.gae_lambda, 0.0, 1.0)
    _float("algo.clip_epsilon", a.clip_epsilon, 0.0, strict_low=True)
    _int("algo.epochs", a.epochs, 1)
    _int("algo.minibatch_size", a.minibatch_size, 1)
    _float("algo.entropy_coef", a.entropy_coef, 0.0)
    _float("algo.critic_coef", a.critic_coef, 0.0)
    _bool("algo.normalize_advantage", a.normalize_advantage)
    _bool("algo.anneal_lr", a.anneal_lr)
    _bool("algo.ortho_init", a.ortho_init)
    _float("algo.max_grad_norm", a.max_grad_norm, 0.0, strict_low=True, allow_none=True)
    _float("algo.reward_scale", a.reward_scale, 0.0, strict_low=True)
    if t.frames_per_batch % a.minibatch_size:
        raise ValueError(
            f"config key 'algo.minibatch_size' ({a.minibatch_size}) must divide "
            f"train.frames_per_batch ({t.frames_per_batch})"
        )


def _check_dqn(a: DQNSettings) -> None:
    _choice("algo.optimizer", a.optimizer, OPTIMIZERS)
    _choice("algo.loss_function", a.loss_function, CRITIC_LOSSES)
    _choice("algo.target_update", a.target_update, ("hard", "soft"))
    _float("algo.lr", a.lr, 0.0, strict_low=True)
    _float("algo.gamma", a.gamma, 0.0, 1.0)
    _float("algo.eps_start", a.eps_start, 0.0, 1.0)
    _float("algo.eps_end", a.eps_end, 0.0, 1.0)
    _int("algo.eps_frames", a.eps_frames, 1)
    _int("algo.buffer_size", a.buffer_size, 1)
    _int("algo.batch_size", a.batch_size, 1)
    _int("algo.updates_per_batch", a.updates_per_batch, 1)
    _int("algo.learning_starts", a.learning_starts, 0)
    _bool("algo.double_dqn", a.double_dqn)
    _int("algo.target_update_interval", a.target_update_interval, 1)
    _float("algo.tau", a.tau, 0.0, 1.0, strict_low=True)
    _float("algo.max_grad_norm", a.max_grad_norm, 0.0, strict_low=True, allow_none=True)
    _float("algo.reward_scale", a.reward_scale, 0.0, strict_low=True)


def _check_imitation(im: ImitationSettings, t: TrainSettings, algo: Any) -> None:
    for key in ("rounds", "frames_per_round", "epochs", "minibatch_size", "num_envs"):
        _int(f"imitation.{key}", getattr(im, key), 1)
    _int("imitation.critic_warmup_batches", im.critic_warmup_batches, 0)
    _float("imitation.lr", im.lr, 0.0, strict_low=True)
    if im.dynamic_density is not None:
        _float("imitation.dynamic_density", im.dynamic_density, 0.0)
        if im.dynamic_density >= 1.0:
            raise ValueError(
                f"config key 'imitation.dynamic_density' must be in [0, 1), got {im.dynamic_density!r}"
            )
    if t.imitation is not None and algo.name not in PPO_NAMES:
        raise ValueError(
            f"config key 'train.imitation' ({t.imitation!r}) warm-starts a PPO actor, "
            f"but algo.name is {algo.name!r}"
        )


def _check_model(m: ModelSettings) -> None:
    _choice("model.name", m.name, MODEL_NAMES)
    _int("model.hidden", m.hidden, 1)
    if m.name != "cnn":
        for key in ("channels", "strides"):
            if getattr(m, key) is not None:
                raise ValueError(f"config key 'model.{key}' is only for model=cnn, got {getattr(m, key)!r}")
        return
    if not isinstance(m.channels, list) or not m.channels:
        raise ValueError(f"config key 'model.channels' must be a non-empty list for cnn, got {m.channels!r}")
    for i, c in enumerate(m.channels):
        _int(f"model.channels[{i}]", c, 1)
    if not isinstance(m.strides, list) or len(m.strides) != len(m.channels):
        raise ValueError(
            f"config key 'model.strides' must list one stride per model.channels entry "
            f"({len(m.channels)}), got {m.strides!r}"
        )
    for i, st in enumerate(m.strides):
        _int(f"model.strides[{i}]", st, 1)
        if st > 2:
            raise ValueError(f"config key 'model.strides[{i}]' must be 1 or 2, got {st!r}")


def run_settings(cfg: Any) -> RunSettings:
    """Validate the composed root config (env and training parts) and return typed settings.

    Raises:
        ValueError: naming the dotted key and the bad value.
        FileNotFoundError: for a missing ``map.path``.
    """
    world = env_settings(cfg)
    train = build_section(TrainSettings, "train", config_node(cfg, "train"))
    _check_train(train)

    algo_node = config_node(cfg, "algo")
    name = algo_node.get("name", "ppo")
    _choice("algo.name", name, ALGO_NAMES)
    if name in PPO_NAMES:
        algo: PPOSettings | DQNSettings = build_section(PPOSettings, "algo", algo_node)
        _check_ppo(algo, train)
    else:
        algo = build_section(DQNSettings, "algo", algo_node)
        _check_dqn(algo)

    model = build_section(ModelSettings, "model", config_node(cfg, "model"))
    _check_model(model)

    logger = build_section(LoggerSettings, "logger", config_node(cfg, "logger"))
    _choice("logger.name", logger.name, LOGGER_NAMES)
    _int("logger.flush_secs", logger.flush_secs, 1)
    imitation = build_section(ImitationSettings, "imitation", config_node(cfg, "imitation"))
    _check_imitation(imitation, train, algo)
    return RunSettings(world=world, train=train, algo=algo, model=model, logger=logger, imitation=imitation)
