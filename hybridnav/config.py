"""The schema of the config tree (``conf/``): typed settings, registered with Hydra, checked once.

Every node that the YAML files under ``conf/`` compose is a frozen dataclass here, and importing this module
registers them with Hydra's ``ConfigStore``:

* ``schema/config`` (:class:`TrainConfig`) and ``schema/eval`` (:class:`EvalConfig`): the roots of
  ``conf/config.yaml`` (``train.py``) and ``conf/eval.yaml`` (``eval.py``), first in their defaults lists
  (``- schema@_global_: config``);
* ``schema/algo/<family>``, ``schema/model/<name>``, ``schema/logger/<name>``: the groups whose keys depend on
  the option; each option's YAML extends its schema (``- /schema/algo@_here_: ppo``, then ``_self_``).

Every default is written once, here: a field's default is the value a composed config holds unless a YAML
option or an override sets it. The YAML files under ``conf/`` hold only what an option changes (``env=static``
sets ``env.name`` and ``env.dynamic_density``); the default option of a group (``env=dynamic``,
``algo=ppo``, ``fov=paper``, ...) changes nothing. Composing ``conf/`` therefore needs this module imported
(``hybridnav.compose``, ``train.py`` and ``eval.py`` import it).

Hydra then rejects a wrong type (``fov.size=abc``) or an unknown key (``train.epochs=3``, a typo in a YAML
file) while composing, naming the full key. A config that arrives as a plain dict (a checkpoint's stored
config, a hand-made dict) gets the same schema through :func:`typed`; a ``+key=value`` override, which
Hydra force-adds, is rejected there. What a type cannot say (ranges, cross-field rules) is checked once,
after composition, with the ``check_*`` helpers below: :func:`world_settings` for the env groups,
:func:`hybridnav.training.config.run_settings` and :func:`hybridnav.evaluation.settings.eval_settings` for
the rest. Every error is a ``ValueError`` naming the dotted key and the value, before any work starts.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TypeVar

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException, ValidationError

if TYPE_CHECKING:
    import torch

T = TypeVar("T")

#: ``map.kind``: random cells, a fixed MovingAI file, a structured family (:mod:`hybridnav.maps.families`),
#: or a mixture of the families (``mix``: each world draws its family).
MAP_KINDS = ("random", "movingai", "maze", "rooms", "warehouse", "mix")
MAP_FAMILIES = ("random", "maze", "rooms", "warehouse")
#: ``env.action_mask``: none (the paper), static (static cells and the map edge), shield (also cells a
#: visible moving obstacle could be on after the step).
ACTION_MASKS = ("none", "static", "shield")


# ------------------------------------------------------------------------------------------ env groups
@dataclass(frozen=True)
class LayoutSettings:
    """``map.layout``: the structured families' parameters (:class:`hybridnav.maps.families.FamilyParams`);
    each is a number or an inclusive ``[lo, hi]`` range drawn per world."""

    corridor: Any = 2  #: maze corridor width (MovingAI ``maze-*-*-W``), >= 1
    room: Any = 8  #: rooms: wall pitch (``room-*-*-K``): room - 1 free cells a side, >= 3
    door: Any = 1  #: rooms: door width, >= 1
    extra_doors: Any = 0.5  #: rooms: probability of a door in a wall segment beyond a spanning tree
    shelf_length: Any = 10  #: warehouse: shelf block length (columns), >= 1
    shelf_depth: Any = 2  #: warehouse: shelf block depth (rows), >= 1
    aisle: Any = 1  #: warehouse: aisle width, >= 1
    margin: Any = 3  #: warehouse: free band around the shelves, >= 0


@dataclass(frozen=True)
class MixSettings:
    """``map.mix``: the mixture of families of ``map=mix``."""

    #: family -> weight of a world's family (unnormalised, >= 0, at least one > 0)
    weights: dict[str, float] = field(
        default_factory=lambda: {"random": 1.0, "maze": 1.0, "rooms": 1.0, "warehouse": 1.0}
    )
    #: family -> static density (number or ``[lo, hi]``) for that family, instead of ``map.static_density``
    densities: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class MapSettings:
    """``map`` group: which static map a world is built on and how worlds are pooled."""

    #: ``random`` (a new random map per world), ``movingai`` (a fixed file), ``maze``, ``rooms``,
    #: ``warehouse`` (a new structured map per world) or ``mix`` (each world draws its family)
    kind: str = "random"
    height: int | None = 50  #: rows H of the canvas (generated maps; null for movingai: read from the file)
    width: int | None = 50  #: columns W
    #: blocked fraction in [0, 1), a number or a ``[lo, hi]`` range drawn per world: on random maps the
    #: exact share of blocked cells, on the structured families the clutter added to the layout
    static_density: Any = 0.2
    #: ``[lo, hi]`` side of the rectangle a generated map occupies on the canvas (height and width drawn
    #: separately, its position uniformly; the rest is blocked); null: the whole canvas
    size: Any = None
    layout: LayoutSettings = field(default_factory=LayoutSettings)
    mix: MixSettings = field(default_factory=MixSettings)
    path: str | None = None  #: MovingAI ``.map`` file (``map=movingai``)
    pool_size: int = 1024  #: worlds generated ahead of time, in one batch
    pool_reuse: int = 1  #: episodes per world before the pool is regenerated (1: a new world each)
    #: draw the next pool's seed when this one arrives and prepare that pool ahead (else when needed)
    prefetch: bool = True
    #: with ``prefetch``: generate the next pool in a background thread while this one is played
    #: (true), or on ``workers`` threads when it is needed (false: faster on a CPU-only machine, where
    #: the thread competes with torch for the cores); the same worlds either way
    prefetch_thread: bool = False
    #: threads generating a pool; None: 1 in the background thread, else torch's intra-op thread count
    #: (the generation then runs where torch would, on the same cores)
    workers: int | None = None


@dataclass(frozen=True)
class EnvSettings:
    """``env`` group: moving obstacles, collisions and the step limit."""

    name: str = "dynamic"  #: ``dynamic`` or ``static`` (informational)
    #: moving obstacles = round(density * H * W), density in [0, 1): a number, or a ``[lo, hi]`` range
    #: that each world draws its density from (uniformly), so worlds differ in their obstacle count
    dynamic_density: Any = 0.01
    p_wait: float = 0.9  #: probability that a blocked obstacle waits rather than reverses
    collision_ends_episode: bool = True  #: a collision terminates the episode as a failure
    max_steps: int | None = None  #: truncation limit; None means H * W
    action_mask: str = "none"  #: ``"action_mask"`` output: ``none``, ``static`` or ``shield``


@dataclass(frozen=True)
class GuidanceSettings:
    """``guidance`` group: the two halves of the A* guidance, switchable separately."""

    name: str = "on"
    observe: bool = True  #: show the local path segment P_l in the observation
    reward: bool = True  #: pay the r2 / r1 + N_e * r3 guidance terms of Eq. 1
    #: re-anchor the guidance at the robot: show the shortest static path from its current cell (descent
    #: on the goal's distance field) and pay r2 for each new minimum distance to the goal (needs the
    #: guidance on: observe or reward)
    replan: bool = False
    #: show the goal's static distance field in the guidance channel instead of the path: each cell's
    #: ``(d(robot) - d(cell)) / (2 (S - 1))`` clipped to [-1, 1] (how much closer to the goal it is), -1 on
    #: static cells, outside the map and on cells cut off from the goal (needs ``replan``, whose reward
    #: reads the same field)
    field: bool = False
    #: with ``field``, show the goal's own cell as 2, above every field value (the path guidance shows the
    #: goal as 2 too); without it the goal is the one free cell with no neighbour closer to the goal
    field_goal: bool = False


@dataclass(frozen=True)
class RewardSettings:
    """``reward`` group: the constants of Eq. 1."""

    r1: float = -1.0  #: every step that does not advance along the guidance
    r2: float = 10.0  #: a step onto the next guidance cell
    r3: float = 4.0  #: per guidance cell advanced when rejoining the path
    r_collision: float = -100.0  #: static obstacle, map edge or moving obstacle
    r_terminal: float = 100.0  #: reaching the goal


@dataclass(frozen=True)
class FovSettings:
    """``fov`` group: the local field of view."""

    size: int = 15  #: H_l = W_l, odd and >= 3
    stack: int = 3  #: N_t, frames of history stacked in the observation
    #: view-channel value of a moving obstacle (0 free and 1 static are fixed). The paper does not fix the
    #: values; 2 makes them "more blocked than a wall", so that what a network learns about walls (a
    #: positive input ahead: do not step there) carries over; -1 keeps them apart from walls instead
    moving_value: float = 2.0


@dataclass(frozen=True)
class WorldSettings:
    """Everything the environment needs, validated."""

    map: MapSettings
    env: EnvSettings
    guidance: GuidanceSettings
    reward: RewardSettings
    fov: FovSettings
    seed: int = 0


def obs_shape(settings: WorldSettings | FovSettings) -> tuple[int, int, int]:
    """One observation's shape ``(2 * fov.stack, fov.size, fov.size)``: a view and a guidance channel per
    stacked frame (the env's ``"observation"``, the networks' input, a checkpoint's ``obs_shape``)."""
    fov = settings.fov if isinstance(settings, WorldSettings) else settings
    return (2 * fov.stack, fov.size, fov.size)


# ------------------------------------------------------------------------------------- training groups
@dataclass(frozen=True)
class SubmititSettings:
    """``train.submitit``: the job of each worker of ``collector=distributed`` with
    ``distributed_launcher=submitit`` (one submitit job per worker: :mod:`hybridnav.training.distributed`)."""

    cluster: str = "slurm"  #: ``slurm`` (an sbatch job per worker) or ``local`` (a local process per worker)
    partition: str | None = None  #: Slurm partition (null: the cluster's default)
    account: str | None = None  #: Slurm account to charge (null: the user's default)
    qos: str | None = None  #: Slurm quality of service (null: the default)
    timeout_min: int = 60  #: time limit of each worker job, in minutes (give it the whole run)
    cpus_per_worker: int = 4  #: CPUs of each worker job (Slurm ``--cpus-per-task``)
    gpus_per_worker: int = 0  #: GPUs of each worker job (Slurm ``--gpus-per-node``); the envs run on CPU
    mem_gb: float | None = None  #: memory of each worker job in GB (null: the partition's default)
    #: shell lines run in each worker job before the worker starts (``module load ...``, ``source .venv/...``)
    setup: list[str] = field(default_factory=list)
    #: further ``#SBATCH`` options, name -> value (``{constraint: cpu, exclusive: true}``)
    additional_parameters: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TrainSettings:
    """``train`` node: budget, batching, device, evaluation and checkpoint cadence."""

    total_frames: int = 5_000_000  #: env steps to train for (rounded up to whole batches)
    num_envs: int = 128  #: envs stepped together in one batched env (per worker for ``multi``)
    frames_per_batch: int = 8192  #: env steps collected between updates (all workers together)
    device: str = "cpu"  #: ``cpu`` or ``cuda`` / ``cuda:N`` (env, policy and update)
    #: ``single`` (TorchRL ``Collector``), ``multi`` (``MultiSyncCollector``) or ``distributed``
    #: (torch.distributed workers: :mod:`hybridnav.training.distributed`)
    collector: str = "single"
    num_workers: int = 2  #: worker processes for ``collector=multi`` and ``distributed``
    #: how ``collector=distributed`` starts workers: ``mp`` (local processes) or ``submitit`` (a job each,
    #: set in ``train.submitit``: Slurm, or local processes)
    distributed_launcher: str = "mp"
    distributed_backend: str = "gloo"  #: torch.distributed backend of ``collector=distributed``
    distributed_port: int | None = None  #: TCP port the workers reach the trainer on (None: a free one)
    #: address the ``submitit`` workers reach the trainer on (None: this host's, from its host name); the
    #: ``mp`` workers always use localhost
    distributed_address: str | None = None
    submitit: SubmititSettings = field(default_factory=SubmititSettings)  #: the worker jobs of ``submitit``
    num_threads: int | None = None  #: torch intra-op threads in the trainer (None: torch's default)
    precision: str = "fp32"  #: ``fp32`` or ``bf16`` (large products under autocast: models.precision)
    eval_every: int = 500_000  #: frames between greedy evaluations (0: only at the end)
    eval_episodes: int = 256  #: episodes (one per fixed eval world) per evaluation
    eval_seed_offset: int = 10_000  #: eval worlds use ``seed + eval_seed_offset``, disjoint from training
    eval_image: bool = True  #: log one rendered eval episode as an image (``eval/episode``)
    checkpoint_every: int = 500_000  #: frames between ``checkpoints/last.pt`` writes (0: only at the end)
    log_every: int = 100_000  #: frames between console log lines when no progress bar is shown
    progress: str = "auto"  #: ``auto`` (bar on a TTY, else log lines), ``bar`` or ``lines``
    #: checkpoint to continue from (same experiment config required), or auto: this run directory's own
    #: checkpoints/last.pt when it exists (continued in place), else a fresh start
    resume: str | None = None
    #: DQN: store the replay buffer in checkpoints/last.pt, so a resumed run continues exactly (its size on
    #: disk: docs/training.md)
    save_replay_buffer: bool = False
    imitation: str | None = None  #: expert for an imitation warm start before PPO (None: from scratch)
    #: checkpoint whose networks a fresh run starts from (fine-tuning: same algo, model and observation; a
    #: fresh optimizer, frame 0; a resumed run restores its own checkpoint instead)
    init_from: str | None = None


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
    anneal_lr: bool = True  #: learning rate falls linearly from ``lr`` to 0 over the frame budget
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
class MLPSettings:
    """``model=mlp``: the paper's encoder (section IV.A), flatten 2*N_t*H_l*W_l -> Linear(hidden) -> ReLU ->
    Linear(out) (:class:`hybridnav.models.MLP`); the PPO critic and the DQN Q-network have the same shape."""

    name: str = "mlp"
    hidden: int = 128  #: hidden width (the paper: 128)


@dataclass(frozen=True)
class CNNSettings:
    """``model=cnn``: one 3x3 convolution (padding 1, then ReLU) per ``channels`` entry, with the stride of
    the same ``strides`` entry, then flatten -> Linear(hidden) -> ReLU -> Linear(out)
    (:class:`hybridnav.models.CNN`). The defaults map 6 -> 16 channels at stride 2 (15x15 -> 8x8), 16 -> 32
    at 8x8, 2048 -> 128 -> 5."""

    name: str = "cnn"
    hidden: int = 128  #: hidden width
    channels: list[int] = field(default_factory=lambda: [16, 32])  #: output channels of each convolution
    strides: list[int] = field(default_factory=lambda: [2, 1])  #: stride (1 or 2) of each convolution


@dataclass(frozen=True)
class RecurrentSettings:
    """``model=gru``: a recurrent policy (:class:`hybridnav.models.RecurrentNetworks`, PPO only). An encoder
    (the ``encoder`` network's layers, its output sized ``hidden``, then ReLU) feeds a TorchRL
    ``GRUModule`` or ``LSTMModule`` (``cell``) of ``memory`` units, whose output feeds the actor's logits
    and the critic's value (one linear head each; actor and critic share encoder and cell). The recurrent
    state is carried by the collector, reset at episode starts, and replayed by the PPO loss over the
    stored trajectories."""

    name: str = "gru"
    cell: str = "gru"  #: ``gru`` or ``lstm``
    encoder: str = "mlp"  #: the encoder's layers: ``mlp`` or ``cnn`` (then ``channels`` / ``strides``)
    hidden: int = 128  #: the encoder's hidden width and its output width (the cell's input)
    memory: int = 128  #: the cell's hidden state size
    channels: list[int] = field(default_factory=lambda: [16, 32])  #: ``encoder=cnn``: channels per conv
    strides: list[int] = field(default_factory=lambda: [2, 1])  #: ``encoder=cnn``: stride per conv
    skip: bool = False  #: the heads read the encoder's output beside the cell's (a path around the cell)


#: ``model`` group: the settings (and schema) of each option.
ModelSettings = MLPSettings | CNNSettings | RecurrentSettings


@dataclass(frozen=True)
class TensorboardSettings:
    """``logger=tensorboard`` (the default): TensorBoard event files in the run directory."""

    name: str = "tensorboard"
    flush_secs: int = 30  #: how often the event writer flushes to disk


@dataclass(frozen=True)
class CSVSettings:
    """``logger=csv``: one CSV file per scalar (``<run>/csv/scalars/<tag>.csv``), PNG images, text."""

    name: str = "csv"


@dataclass(frozen=True)
class WandbSettings:
    """``logger=wandb``: a Weights & Biases run (needs ``pip install wandb``), files in the run dir."""

    name: str = "wandb"
    project: str = "hybridnav"  #: W&B project
    entity: str | None = None  #: W&B team or user (None: your default entity)
    group: str | None = None  #: W&B run group, e.g. one per sweep (None: none)
    mode: str = "online"  #: ``online``, ``offline`` (sync later with ``wandb sync``) or ``disabled``


#: ``logger`` group: the settings (and schema) of each option.
LoggerSettings = TensorboardSettings | CSVSettings | WandbSettings
LOGGERS: dict[str, type] = {"tensorboard": TensorboardSettings, "csv": CSVSettings, "wandb": WandbSettings}
WANDB_MODES = ("online", "offline", "disabled")


IMITATION_TIES = ("first", "any")  #: choices of ``imitation.ties``
IMITATION_SEQUENCE_ORDERS = ("shuffled", "rows")  #: choices of ``imitation.sequence_order``
IMITATION_LR_SCHEDULES = ("constant", "cosine")  #: choices of ``imitation.lr_schedule``


@dataclass(frozen=True)
class ImitationSettings:
    """``imitation`` node: how the warm start runs (used only when ``train.imitation`` names an expert)."""

    rounds: int = 4  #: data-collection rounds; round 0 the expert drives, later the learner (DAgger)
    frames_per_round: int = 200_000  #: labelled states collected per round
    epochs: int = 2  #: passes over all the data gathered so far, after each round
    #: states each of those passes draws, without replacement, from all gathered so far (null: all of
    #: them); caps a fit's cost, which otherwise grows with every round
    fit_states: int | None = None
    #: loss weight of the states that show a moving obstacle within two moves of the robot (the only
    #: states whose next step can collide); every other state weighs 1, so 1 weighs all alike
    near_weight: float = 1.0
    #: loss weight of the states that show the goal within ``goal_radius`` moves of the robot (Manhattan,
    #: in the view); it multiplies ``near_weight`` where both apply, and 1 weighs all alike
    goal_weight: float = 1.0
    goal_radius: int = 3  #: moves from the robot within which the goal makes a state weigh ``goal_weight``
    minibatch_size: int = 1024  #: states per gradient step
    lr: float = 1e-3  #: Adam learning rate of the cloning loss
    #: ``constant``: every step at ``lr``; ``cosine``: each round's fit anneals the rate from ``lr`` to 0
    #: along a half cosine over its passes (the next round starts at ``lr`` again)
    lr_schedule: str = "constant"
    num_envs: int = 256  #: envs stepped together while collecting
    critic_warmup_batches: int = 4  #: first PPO batches that train only the critic (actor kept)
    dynamic_density: float | None = None  #: moving-obstacle density of the imitation worlds (None: env's)
    #: what counts as the expert's answer: ``first`` its own action (the first best move in action order);
    #: ``any`` every action it rates best (the loss is minus the log of their total probability)
    ties: str = "first"
    #: ``model=gru``: steps of each truncated-backprop window the fit replays the cell over (the state
    #: carried from window to window along each env's row, its gradient cut at the window's start); 1,
    #: each step's loss from the state its row's replay brings to it, fitted best on a small imitation
    sequence_length: int = 1
    #: ``model=gru``: how the fit's minibatches draw the windows: ``shuffled`` windows of any rows and times,
    #: each from the state its row's replay at the epoch's start carries to it; ``rows`` whole rows, window
    #: after window, each from the state the previous window ended in
    sequence_order: str = "shuffled"
    #: the fit's data augmentation: each minibatch is seen in one view of the grid drawn at random from
    #: ``flips`` (4) or ``dihedral`` (8), observations, masks and expert actions turned alike
    #: (:mod:`hybridnav.models.symmetry`); null: as gathered
    symmetry: str | None = None


# ---------------------------------------------------------------------------------------- eval groups
@dataclass(frozen=True)
class EvalSettings:
    """``eval`` node of ``conf/eval.yaml``."""

    episodes: int = 500  #: episodes to run (one world each), >= 1
    seed: int = 12345  #: seed of the evaluation worlds; keep it apart from training seeds
    num_envs: int = 32  #: envs stepped together (capped at the episode count)
    pool_size: int = 500  #: worlds generated at once; more episodes run in pools seeded seed, seed+1, ...
    render: int = 0  #: write GIF + final-frame PNG of the first ``render`` episodes (0 = none)
    fps: float = 8.0  #: frames per second of the GIFs
    trail: int = 3  #: cells of each moving obstacle's past drawn as a fading trail
    max_frames: int = 300  #: longer episodes are subsampled to this many GIF frames
    cell_px: int | None = None  #: pixels per cell in pictures; null = fit the map into ~560 px
    progress: bool = True  #: show a tqdm progress bar
    device: str = "cpu"  #: torch device for the env and the policy
    #: learned policies: ``greedy`` (argmax) or ``sample`` (draw from the actor's distribution,
    #: torch's RNG seeded from ``seed``); classical policies take ``greedy`` only
    actions: str = "greedy"
    #: the frozen-obstacle escape (:class:`~hybridnav.rollout.escape.FrozenEscape`): once the robot has
    #: stood still ``escape_after`` steps beside moving obstacles none of which moved for as long, it
    #: plans around them as walls for ``escape_steps`` steps; null = off (the policy alone)
    escape_after: int | None = None
    escape_steps: int = 6  #: steps of each escape, >= 1
    #: the cycle escape: the same escape also starts once the robot has stood on at most three cells
    #: over the last ``escape_cycle`` steps with no moving obstacle within two cells; null = off
    escape_cycle: int | None = None
    #: learned policies: average the network's scores over mirrored and turned views of the observation
    #: (:mod:`hybridnav.models.symmetry`): ``flips`` (4 views) or ``dihedral`` (8); null = the one view
    symmetry: str | None = None


@dataclass(frozen=True)
class PolicySettings:
    """``policy`` group of ``conf/eval.yaml``."""

    name: str = "astar"  #: one of :data:`hybridnav.rollout.policies.POLICIES`


# -------------------------------------------------------------------------------------------- roots
#: ``algo`` group: the schema of each learner family (``ppo`` and ``ppo_paper`` share ``ppo``); which
#: algorithm name belongs to which family is :data:`ALGORITHMS`.
ALGO_SCHEMAS: dict[str, type] = {"ppo": PPOSettings, "dqn": DQNSettings}


@dataclass(frozen=True)
class AlgorithmSpec:
    """One entry of :data:`ALGORITHMS`."""

    #: learner family: ``ppo`` (:class:`~hybridnav.training.ppo.PPO`) or ``dqn``; also the schema of the
    #: ``algo`` node (``conf/algo/*.yaml`` extend ``/schema/algo/<family>``) and the eval policy name
    family: str
    summary: str  #: one line for listings

    @property
    def settings(self) -> type[PPOSettings] | type[DQNSettings]:
        """The dataclass (and Hydra schema) of this algorithm's ``algo`` node."""
        return ALGO_SCHEMAS[self.family]


#: ``algo.name`` -> what it is. ``conf/algo/<name>.yaml`` sets what the option changes in its schema.
ALGORITHMS: dict[str, AlgorithmSpec] = {
    "ppo": AlgorithmSpec("ppo", "PPO with the tuned defaults (Adam 3e-4, rewards scaled by 0.01)"),
    "ppo_paper": AlgorithmSpec("ppo", "PPO with the paper's RMSprop 3e-5 and raw Eq. 1 rewards"),
    "dqn": AlgorithmSpec("dqn", "double DQN with the paper's epsilon-greedy schedule"),
}
ALGO_NAMES: tuple[str, ...] = tuple(ALGORITHMS)


def names_of(family: str) -> tuple[str, ...]:
    """The algorithm names of a learner family: ``names_of("ppo") == ("ppo", "ppo_paper")``."""
    return tuple(name for name, spec in ALGORITHMS.items() if spec.family == family)


PPO_NAMES = names_of("ppo")
DQN_NAMES = names_of("dqn")
#: ``model`` group: the schema of each option (the networks: :data:`hybridnav.models.MODELS`).
MODEL_SCHEMAS: dict[str, type] = {"mlp": MLPSettings, "cnn": CNNSettings, "gru": RecurrentSettings}
#: ``model.cell`` of ``model=gru``: the TorchRL recurrent module of each choice
RECURRENT_CELLS = ("gru", "lstm")


@dataclass
class _WorldNodes:
    """The nodes both roots share: what a world is (the env's :class:`WorldSettings`)."""

    map: MapSettings = field(default_factory=MapSettings)
    env: EnvSettings = field(default_factory=EnvSettings)
    guidance: GuidanceSettings = field(default_factory=GuidanceSettings)
    reward: RewardSettings = field(default_factory=RewardSettings)
    fov: FovSettings = field(default_factory=FovSettings)


@dataclass
class TrainConfig(_WorldNodes):
    """Root of ``conf/config.yaml`` (``train.py``), ConfigStore ``schema/config``."""

    algo: Any = MISSING  #: typed by the option's schema (``schema/algo/*``)
    model: Any = MISSING  #: ``schema/model/*``
    logger: Any = MISSING  #: ``schema/logger/*``
    train: TrainSettings = field(default_factory=TrainSettings)
    imitation: ImitationSettings = field(default_factory=ImitationSettings)
    seed: int = 0
    #: the preset this run was composed from (``+experiment=<name>``, ``conf/experiment/``); each preset
    #: sets it, so a checkpoint's stored config names its recipe
    experiment: str | None = None


@dataclass
class EvalConfig(_WorldNodes):
    """Root of ``conf/eval.yaml`` (``eval.py``), ConfigStore ``schema/eval``."""

    policy: PolicySettings = field(default_factory=PolicySettings)
    checkpoint: str | None = None  #: trained model for policy=ppo / dqn: a file, or a shipped model's name
    eval: EvalSettings = field(default_factory=EvalSettings)
    seed: int = MISSING  #: the env seed; ``conf/eval.yaml`` sets it to ``${eval.seed}``


def _schema_node(cls: type) -> DictConfig:
    """``cls`` as a typed OmegaConf node that config can be merged into (frozen dataclasses give read-only
    nodes; the settings objects stay frozen, the schema nodes must not)."""
    node = OmegaConf.structured(cls)

    def thaw(n: DictConfig) -> None:
        OmegaConf.set_readonly(n, False)
        for key in n:
            if not OmegaConf.is_missing(n, key) and isinstance(n[key], DictConfig):
                thaw(n[key])

    thaw(node)
    return node


def register_schemas() -> None:
    """Register every schema node with Hydra's ConfigStore (idempotent; run when this module is imported)."""
    cs = ConfigStore.instance()
    cs.store(group="schema", name="config", node=_schema_node(TrainConfig))
    cs.store(group="schema", name="eval", node=_schema_node(EvalConfig))
    for group, table in (("algo", ALGO_SCHEMAS), ("model", MODEL_SCHEMAS), ("logger", LOGGERS)):
        for name, cls in table.items():
            cs.store(group=f"schema/{group}", name=name, node=_schema_node(cls))


register_schemas()


# ----------------------------------------------------------------------------- typed nodes and errors
def config_node(cfg: Any, name: str) -> dict:
    """The node ``name`` of a composed config as a plain dict ({} when absent)."""
    node = cfg.get(name) if cfg is not None else None
    if node is None:
        return {}
    if isinstance(node, DictConfig):
        node = OmegaConf.to_container(node, resolve=True)
    if not isinstance(node, Mapping):
        raise ValueError(f"config key '{name}' must be a mapping, got {node!r}")
    return dict(node)


def flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dict -> ``{"a.b": value}`` with TensorBoard-friendly values (lists and None as str)."""
    out: dict[str, Any] = {}
    if isinstance(node, dict):
        for k, v in node.items():
            out.update(flatten(v, f"{prefix}{k}."))
        return out
    key = prefix[:-1]
    out[key] = node if isinstance(node, (bool, int, float, str)) else str(node)
    return out


def typed(cls: type[T], key: str, node: Any) -> T:
    """The config node ``key`` (a mapping, a ``DictConfig`` or None) as a ``cls``, checked against the same
    schema Hydra uses: unknown keys and values of the wrong type raise ``ValueError`` naming the key."""
    if node is None:
        node = {}
    if isinstance(node, DictConfig):
        node = OmegaConf.to_container(node, resolve=True)
    if not isinstance(node, Mapping):
        raise ValueError(f"config key '{key}' must be a mapping, got {node!r}")
    try:
        merged = OmegaConf.merge(_schema_node(cls), dict(node))
    except OmegaConfBaseException as err:
        raise ValueError(config_error_message(err, key)) from err
    return cls(**OmegaConf.to_container(merged, resolve=True))


_EXPECTED = (  # OmegaConf's words for a node type -> ours
    ("Integer", "an integer"),
    ("Float", "a number"),
    ("valid bool", "true or false"),
    ("to string", "a string"),
    ("ListConfig", "a list"),
)


def _describe(hint: Any) -> str | None:
    """A type annotation in words: ``int | None`` -> ``an integer or null``."""
    args = typing.get_args(hint)
    if type(None) in args:
        inner = [a for a in args if a is not type(None)]
        word = _describe(inner[0]) if len(inner) == 1 else None
        return f"{word} or null" if word else None
    if typing.get_origin(hint) is list:
        item = _describe(args[0]) if args else None
        return f"a list of {item.split(' ', 1)[1]}s" if item and item.startswith("a") else "a list"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(hint)


def config_error_message(err: OmegaConfBaseException, prefix: str = "") -> str:
    """One line for an OmegaConf error raised while merging into a schema (by :func:`typed`, or by Hydra while
    composing): ``config key 'fov.size' must be an integer, got 'abc'``, ``unknown config key 'train.x' ...``.

    Args:
        err: the error; its ``full_key`` is relative to the node that was merged into.
        prefix: the dotted key of that node (``"fov"``), ``""`` for the root.
    """
    full = err.full_key or ""
    key = f"{prefix}.{full}" if prefix and full else (full or prefix)
    owner = err.object_type if is_dataclass(err.object_type) else None
    if isinstance(err, (ConfigKeyError, ConfigAttributeError)):
        known = f" (known: {[f.name for f in fields(owner)]})" if owner is not None else ""
        return f"unknown config key '{key}'{known}"
    text = str(err.msg or err).strip()
    first = text.splitlines()[0] if text else type(err).__name__
    if isinstance(err, ValidationError):
        must = None
        if owner is not None and isinstance(err.key, str):
            must = _describe(typing.get_type_hints(owner).get(err.key))
        if must is None:
            must = next((ours for theirs, ours in _EXPECTED if theirs in first), None)
        if must is not None:
            return f"config key '{key}' must be {must}, got {err.value!r}"
    return f"config key '{key}': {first}"


# ------------------------------------------------------------------------ range and cross-field checks
def fail(key: str, must: str, value: Any) -> NoReturn:
    """Raise the one error shape: ``config key '<key>' must be <must>, got <value>``."""
    raise ValueError(f"config key '{key}' must be {must}, got {value!r}")


def check_at_least(key: str, value: int | None, low: int, allow_none: bool = False) -> None:
    """``value >= low`` (None passes with ``allow_none``)."""
    if value is None and allow_none:
        return
    if value is None or value < low:
        fail(key, f">= {low}", value)


def check_number(
    key: str,
    value: float | None,
    low: float | None = None,
    high: float | None = None,
    *,
    strict_low: bool = False,
    allow_none: bool = False,
) -> None:
    """A finite number in ``[low, high]`` (``(low, high]`` with ``strict_low``); None passes with
    ``allow_none``."""
    if value is None and allow_none:
        return
    if value is None or not math.isfinite(value):
        fail(key, "a finite number", value)
    if low is not None and (value <= low if strict_low else value < low):
        fail(key, f"{'>' if strict_low else '>='} {low}", value)
    if high is not None and value > high:
        fail(key, f"<= {high}", value)


def check_fraction(key: str, value: float | None, closed: bool = False) -> None:
    """A fraction in ``[0, 1)`` (``[0, 1]`` when ``closed``)."""
    if value is None or not (0.0 <= value <= 1.0 if closed else 0.0 <= value < 1.0):
        fail(key, "in [0, 1]" if closed else "in [0, 1)", value)


def check_choice(key: str, value: Any, choices: tuple[str, ...] | Mapping[str, Any]) -> None:
    """``value`` is one of ``choices`` (a tuple of names, or a table keyed by them)."""
    choices = tuple(choices)
    if value not in choices:
        fail(key, f"one of {choices}", value)


def check_device(key: str, device: str) -> torch.device:
    """Parse ``device`` (``cpu``, ``cuda``, ``cuda:N``); CUDA without CUDA is an error naming ``key``."""
    import torch  # here, not at the top: the schema module stays importable without loading torch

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


def check_range(
    key: str,
    value: Any,
    low: float,
    high: float | None = None,
    integer: bool = False,
    open_high: bool = False,
) -> tuple[float, float]:
    """A number or an inclusive ``[lo, hi]`` range with ``low <= lo <= hi`` (``< high`` with ``open_high``,
    else ``<= high``), as ``(lo, hi)``; integers only with ``integer``."""
    kind = "an integer" if integer else "a number"
    must = f"{kind} or a [lo, hi] range of them, within [{low}, {'inf' if high is None else high}"
    must += ")" if open_high else "]"
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            fail(key, must, list(value))
        lo, hi = value
    else:
        lo = hi = value
    for v in (lo, hi):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not float(v).is_integer()):
            fail(key, must, value)
        if not math.isfinite(v) or v < low or (high is not None and (v >= high if open_high else v > high)):
            fail(key, must, value)
    if lo > hi:
        fail(key, "a [lo, hi] range with lo <= hi", list(value))
    return (float(lo), float(hi))


def as_range(value: float | Sequence[float]) -> tuple[float, float]:
    """A value :func:`check_range` accepted (a number or ``[lo, hi]``) as ``(lo, hi)`` floats."""
    if isinstance(value, (list, tuple)):
        lo, hi = value
        return (float(lo), float(hi))
    return (float(value), float(value))


def _checked_generated_map(m: MapSettings) -> MapSettings:
    """The ``map`` node of a generated family (not ``movingai``), checked, ranges as ``(lo, hi)`` tuples."""
    check_at_least("map.height", m.height, 2)
    check_at_least("map.width", m.width, 2)
    density = check_range("map.static_density", m.static_density, 0.0, 1.0, open_high=True)
    size = None
    if m.size is not None:
        size = check_range("map.size", m.size, 4, integer=True)
        if size[0] > min(m.height, m.width):
            fail(
                "map.size",
                f"at most the canvas side min(map.height, map.width) = {min(m.height, m.width)}",
                m.size,
            )
    layout = m.layout if isinstance(m.layout, LayoutSettings) else LayoutSettings(**m.layout)
    checked = {}
    for f in fields(LayoutSettings):
        low = {"room": 3, "margin": 0}.get(f.name, 1)
        value = getattr(layout, f.name)
        if f.name == "extra_doors":
            checked[f.name] = check_range("map.layout.extra_doors", value, 0.0, 1.0)
        else:
            checked[f.name] = check_range(f"map.layout.{f.name}", value, low, integer=True)
    mix = m.mix if isinstance(m.mix, MixSettings) else MixSettings(**m.mix)
    weights = dict(mix.weights)
    densities = {}
    if m.kind == "mix":
        for name, w in weights.items():
            check_choice("map.mix.weights", name, MAP_FAMILIES)
            check_number(f"map.mix.weights.{name}", w, low=0.0)
        if not any(w > 0 for w in weights.values()):
            fail("map.mix.weights", "at least one weight > 0", weights)
        for name, d in mix.densities.items():
            check_choice("map.mix.densities", name, MAP_FAMILIES)
            densities[name] = check_range(f"map.mix.densities.{name}", d, 0.0, 1.0, open_high=True)
    return replace(
        m,
        static_density=density[0] if density[0] == density[1] else density,
        size=size,
        layout=LayoutSettings(**checked),
        mix=MixSettings(weights=weights, densities=densities),
    )


def world_settings(cfg: Any) -> WorldSettings:
    """The world part of a composed root config (or of a plain dict), validated: a :class:`WorldSettings`
    holding the ``map``, ``env``, ``guidance``, ``reward`` and ``fov`` nodes and the ``seed``, everything
    the environment is built from.

    Raises:
        ValueError: naming the dotted key and the bad value.
        FileNotFoundError: when ``map.path`` does not exist.
    """
    m = typed(MapSettings, "map", config_node(cfg, "map"))
    e = typed(EnvSettings, "env", config_node(cfg, "env"))
    g = typed(GuidanceSettings, "guidance", config_node(cfg, "guidance"))
    r = typed(RewardSettings, "reward", config_node(cfg, "reward"))
    f = typed(FovSettings, "fov", config_node(cfg, "fov"))
    seed = cfg.get("seed", 0) if cfg is not None else 0
    if isinstance(seed, bool) or not isinstance(seed, int):
        fail("seed", "an integer", seed)

    check_choice("map.kind", m.kind, MAP_KINDS)
    check_at_least("map.pool_size", m.pool_size, 1)
    check_at_least("map.pool_reuse", m.pool_reuse, 1)
    check_at_least("map.workers", m.workers, 1, allow_none=True)
    if m.kind != "movingai":
        m = _checked_generated_map(m)
    else:
        if m.path in (None, "", "???"):
            raise ValueError("config key 'map.path' must name a MovingAI .map file for map=movingai")
        if not Path(m.path).is_file():
            raise FileNotFoundError(f"config key 'map.path': map file not found: {m.path}")

    dynamic = check_range("env.dynamic_density", e.dynamic_density, 0.0, 1.0, open_high=True)
    e = replace(e, dynamic_density=dynamic[0] if dynamic[0] == dynamic[1] else dynamic)
    check_fraction("env.p_wait", e.p_wait, closed=True)
    if e.max_steps is not None and e.max_steps < 1:
        fail("env.max_steps", ">= 1 (or null for H*W)", e.max_steps)
    check_choice("env.action_mask", e.action_mask, ACTION_MASKS)

    if g.replan and not (g.observe or g.reward):
        raise ValueError(
            "config key 'guidance.replan' is true but the guidance is off (guidance.observe and "
            "guidance.reward are false): there is no guidance to re-anchor; use guidance=on or replan=false"
        )
    if g.field and not (g.replan and g.observe):
        raise ValueError(
            f"config key 'guidance.field' is true but guidance.replan={g.replan} and guidance.observe="
            f"{g.observe}: the distance field is shown in place of the re-anchored path; set both true"
        )
    if g.field_goal and not g.field:
        raise ValueError(
            "config key 'guidance.field_goal' is true but guidance.field is false: it marks the goal on the "
            "distance field (the path guidance always shows the goal as 2); set guidance.field=true"
        )
    for key in ("r1", "r2", "r3", "r_collision", "r_terminal"):
        check_number(f"reward.{key}", getattr(r, key))

    if f.size < 3 or f.size % 2 == 0:
        fail("fov.size", "odd and >= 3", f.size)
    if not math.isfinite(f.moving_value) or f.moving_value in (0.0, 1.0):
        fail("fov.moving_value", "finite and differ from free (0) and static (1)", f.moving_value)
    check_at_least("fov.stack", f.stack, 1)
    return WorldSettings(map=m, env=e, guidance=g, reward=r, fov=f, seed=int(seed))
