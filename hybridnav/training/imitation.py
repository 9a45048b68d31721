"""Imitation warm start (``train.imitation``): behaviour cloning of a batched expert, then DAgger.

Round 0 lets the expert drive the batched env and records (observation, expert action) pairs. Every
later round lets the *learner* drive (half the envs greedy, half sampling from its softmax, so the data
covers the states the greedy policy reaches and their neighbours) while the expert labels each state
(DAgger: Ross et al., 2011). After each round the learner is trained by cross-entropy on all the data
gathered so far. PPO then starts from these weights. The states are collected by TorchRL's collector,
the one that collects PPO's batches, with a policy that writes the expert's label beside the action.

A recurrent learner (``model=gru``) drives with its state carried from step to step and restarted at
every episode start; its data is kept as each env's rows of consecutive steps, and the fit replays them
as sequences (truncated backpropagation through time, :func:`_fit_sequences`), so the cell learns from
the states its own memory reaches.

The experts (:mod:`hybridnav.experts`) are tensor programs over the whole batch, so labelling costs
about as much as stepping the env. Observations are stored exactly as ``int8`` multiples of a step
(:func:`storage_steps`): twice the value by default, where every observation value is a multiple of 0.5
in [-1, 2]; ``2 (S - 1)`` times it with ``guidance.field``, whose values are multiples of ``1 / (2 (S - 1))``
(``fov.moving_value`` must be such a multiple too). 1,350 bytes per state for the paper's FOV.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Binary, Composite
from torchrl.envs import InitTracker, TransformedEnv
from torchrl.modules import set_recurrent_mode

from hybridnav.config import ImitationSettings, WorldSettings
from hybridnav.env import GridNavEnv
from hybridnav.experts import EXPERTS, IDLE, MOVES, expert_label
from hybridnav.models.actors import masked_scores
from hybridnav.models.recurrent import INIT_KEY, MEMORY_KEY, RecurrentNetworks
from hybridnav.models.symmetry import GROUPS, action_map, view_grid

log = logging.getLogger("hybridnav.train")

#: Added to the run's seed for the imitation worlds (disjoint from training and eval worlds).
IMITATION_SEED_OFFSET = 20_000


def storage_steps(world: WorldSettings) -> int:
    """Stored int8 units per observation unit: 2 (values are multiples of 0.5), or ``2 (S - 1)`` with
    ``guidance.field`` (its values are multiples of ``1 / (2 (S - 1))``)."""
    return 2 * (world.fov.size - 1) if world.guidance.field else 2


def check_storable(world: WorldSettings) -> None:
    """Observations are stored as int8 multiples of ``1 / storage_steps(world)``: ``fov.moving_value``
    must be such a multiple, and every value must fit in [-127, 127] units (checked by
    :func:`hybridnav.training.config.run_settings` before any work when ``train.imitation`` is set)."""
    steps, value = storage_steps(world), world.fov.moving_value
    if value * steps != round(value * steps) or abs(value * steps) > 127 or steps > 127:
        raise ValueError(
            f"config key 'fov.moving_value' must be a multiple of 1/{steps} in [{-127 / steps:g}, "
            f"{127 / steps:g}] for train.imitation (observations are stored as int8 multiples of 1/{steps}"
            f" with fov.size={world.fov.size}, guidance.field={world.guidance.field}), got {value!r}"
        )


#: The most frames in one collector batch: a batch's float observations (and their ``"next"`` copies) are
#: held until they are stored as int8
COLLECT_FRAMES_PER_BATCH = 32_768


class _Labeller(TensorDictModuleBase):
    """The collector's policy while imitating: it writes the expert's action for each state
    (``"expert_action"``) and the action that drives the env (``"action"``): the expert's own (no
    ``learner``, round 0) or the learner's (DAgger rounds), greedy in the first half of the envs and
    sampled from its softmax (drawn from ``generator``) in the rest.

    It declares its outputs in ``spec``, so the collector never calls it just to discover them (that call
    would draw from ``generator``)."""

    def __init__(self, env: GridNavEnv, expert: str, learner: nn.Module | None, generator: torch.Generator):
        super().__init__()
        n = env.batch_size
        self.in_keys = (
            ["observation", "action_mask"]
            if "action_mask" in env.observation_spec.keys()
            else ["observation"]
        )
        # a recurrent learner (model=gru) keeps each env's state here from step to step; the collector's
        # env marks episode starts ("is_init", an InitTracker), where the cell starts from zero
        self.recurrent = isinstance(learner, RecurrentNetworks)
        if self.recurrent:
            self.in_keys = [*self.in_keys, INIT_KEY]
            self.logits = learner.logits_module()
        self.state: dict[str, torch.Tensor] = {}
        self.out_keys = ["action", "expert_action", "expert_choices"]
        self.spec = Composite(
            action=env.action_spec.clone(),
            expert_action=env.action_spec.clone(),
            expert_choices=Binary(n=len(MOVES), shape=(*n, len(MOVES)), dtype=torch.bool, device=env.device),
            shape=n,
        )
        self.env, self.expert, self.learner, self.generator = env, expert, learner, generator
        self.greedy_half = torch.arange(env.num_envs, device=env.device) < env.num_envs // 2

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        label, choices = expert_label(self.expert, self.env, td)
        if self.learner is None:
            action = label
        else:
            if self.recurrent:
                inputs = td.select("observation", INIT_KEY).update(self.state)  # none at the first step
                out = self.logits(inputs)
                self.state = {k: out.get(("next", k)) for k in self.learner.state_keys}
                scores = out.get("logits")
            else:
                scores = self.learner(td.get("observation"))
            logits = masked_scores(scores, td.get("action_mask", None))
            sampled = torch.multinomial(torch.softmax(logits, -1), 1, generator=self.generator).squeeze(1)
            action = torch.where(self.greedy_half, logits.argmax(-1), sampled)
        return td.set("expert_action", label).set("expert_choices", choices).set("action", action)


def _steps_per_batch(steps: int, num_envs: int) -> int:
    """The largest divisor of ``steps`` whose batch stays within :data:`COLLECT_FRAMES_PER_BATCH` frames:
    whole batches cover exactly ``steps`` steps."""
    cap = max(1, COLLECT_FRAMES_PER_BATCH // num_envs)
    return max(d for d in range(1, min(steps, cap) + 1) if steps % d == 0)


@torch.no_grad()
def _collect(
    env: GridNavEnv,
    expert: str,
    learner: nn.Module | None,
    frames: int,
    generator: torch.Generator,
    steps_per_unit: int = 2,
    choices: bool = False,
    sequences: bool = False,
) -> tuple[torch.Tensor, ...]:
    """``frames`` labelled states (rounded up to whole steps of all envs), collected by TorchRL's
    collector from a fresh reset of ``env``: (obs int8 (M, C, S, S) in units of ``1 / steps_per_unit``,
    labels (M,) long expert actions, or with ``choices`` (M, 5) bool the sets of actions it rates best,
    masks (M, 5) bool or None, stats), in step order (step t's envs before step t + 1's).

    With ``sequences`` (a recurrent learner's data) every field keeps each env's row in visiting order
    instead, (N, T, ...), and a fifth tensor (N, T) bool before the stats marks the steps that start
    an episode (each row's first step, and every step after one that ended an episode)."""
    n = env.num_envs
    steps = -(-frames // n)
    chunk = _steps_per_batch(steps, n)
    labeller = _Labeller(env, expert, learner, generator)
    collector = Collector(
        TransformedEnv(env, InitTracker()) if labeller.recurrent else env,
        labeller,
        frames_per_batch=chunk * n,
        total_frames=-1,  # a finite budget would close the env after the last batch
        device=env.device,
        auto_register_policy_transforms=False,
        trust_policy=True,  # the policy runs on the env's device (round 0 has no parameters to tell)
        track_traj_ids=False,
        return_same_td=True,  # each batch is stored (as int8, or cloned) before the next one
    )
    obs_buf, lab_buf, mask_buf, done_buf = [], [], [], []
    agree = episodes = successes = 0
    try:
        for _, batch in zip(range(steps // chunk), collector, strict=False):  # range first: no extra batch
            # (T, N): the order the states were visited in; (N, T) rows of each env's steps for sequences
            step_major = batch if sequences else batch.transpose(0, 1)
            obs = step_major.get("observation")  # (T, N, C, S, S)
            stored = (obs * steps_per_unit).round_().to(torch.int8)
            obs_buf.append(stored.reshape(-1, *obs.shape[2:]))
            label = step_major.get("expert_action").reshape(-1).clone()
            lab_buf.append(
                step_major.get("expert_choices").reshape(-1, len(MOVES)).clone() if choices else label
            )
            if "action_mask" in batch.keys():
                mask_buf.append(step_major.get("action_mask").reshape(label.shape[0], -1).clone())
            agree += int((step_major.get("action").reshape(-1) == label).sum())
            if sequences:
                done_buf.append(batch.get(("next", "done")).reshape(n, -1).clone())
            done = batch.get(("next", "done")).reshape(-1)
            episodes += int(done.sum())
            successes += int(batch.get(("next", "success")).reshape(-1)[done].sum())
    finally:
        collector.shutdown(close_env=False)  # the env serves every round
    stats = {
        "episodes": float(episodes),
        "success_rate": successes / max(episodes, 1),
        "learner_agreement": agree / (steps * n) if learner is not None else 1.0,
    }
    if not sequences:
        masks = torch.cat(mask_buf) if mask_buf else None
        return torch.cat(obs_buf), torch.cat(lab_buf), masks, stats
    shape = (n, steps)
    obs = torch.cat([o.reshape(n, -1, *o.shape[1:]) for o in obs_buf], 1)
    labels = torch.cat([x.reshape(n, -1, *x.shape[1:]) for x in lab_buf], 1)
    masks = torch.cat([x.reshape(n, -1, x.shape[-1]) for x in mask_buf], 1) if mask_buf else None
    done = torch.cat(done_buf, 1)
    starts = torch.ones(shape, dtype=torch.bool, device=done.device)
    starts[:, 1:] = done[:, :-1]
    return obs, labels, masks, starts, stats


class _Gathered:
    """The labelled states of every round so far, in one buffer per field (observations, labels, masks).

    The first of ``rounds`` rounds sizes the buffers for them all (every round gathers as many states),
    so the data is held once: no per-round copy next to a concatenation of them all. A round larger than
    the room left grows the buffers."""

    def __init__(self, rounds: int) -> None:
        self.rounds = rounds
        self.appended = 0
        self.size = 0
        self.buffers: list[torch.Tensor | None] = []

    def append(self, *parts: torch.Tensor | None) -> None:
        n = parts[0].shape[0]
        rows = self.size + n * max(1, self.rounds - self.appended)  # room for this round and the rest
        if not self.buffers:
            self.buffers = [None if p is None else p.new_empty((rows, *p.shape[1:])) for p in parts]
        elif self.size + n > self.buffers[0].shape[0]:
            self.buffers = [None if b is None else _grown(b, self.size, rows) for b in self.buffers]
        for b, p in zip(self.buffers, parts, strict=True):
            if b is not None:
                b[self.size : self.size + n] = p
        self.size += n
        self.appended += 1

    def views(self) -> tuple[torch.Tensor | None, ...]:
        """The filled part of each buffer (views, no copy)."""
        return tuple(None if b is None else b[: self.size] for b in self.buffers)


def _grown(buffer: torch.Tensor, used: int, rows: int) -> torch.Tensor:
    out = buffer.new_empty((rows, *buffer.shape[1:]))
    out[:used] = buffer[:used]
    return out


@dataclass(frozen=True)
class NearStates:
    """Which stored observations show a moving obstacle within two moves of the robot, and their weight.

    Only there can the next step collide: an obstacle moves at most one cell per step, so one that can
    enter a cell next to the robot stands at most two moves from it. ``channel`` is the latest frame's
    view channel, ``value`` a moving obstacle's int8 code in it, ``weight`` the loss weight of such a
    state (every other state weighs 1)."""

    channel: int
    value: int
    half: int
    weight: float

    @classmethod
    def of(cls, world: WorldSettings, steps_per_unit: int, weight: float) -> NearStates:
        fov = world.fov
        value = round(fov.moving_value * steps_per_unit)
        return cls(channel=2 * (fov.stack - 1), value=value, half=fov.size // 2, weight=weight)

    def mask(self, obs: torch.Tensor) -> torch.Tensor:
        """(B,) bool: a moving obstacle within Manhattan distance 2 of the centre in ``obs`` (B, C, S, S)."""
        h = self.half
        view = obs[:, self.channel, h - 2 : h + 3, h - 2 : h + 3] == self.value
        r = torch.arange(-2, 3, device=obs.device).abs()
        diamond = (r.unsqueeze(1) + r.unsqueeze(0)) <= 2
        return (view & diamond).flatten(1).any(1)

    def weights(self, obs: torch.Tensor) -> torch.Tensor:
        """(B,) float32 loss weights: ``weight`` on near states, 1 elsewhere."""
        near = self.mask(obs)
        return torch.where(near, torch.tensor(self.weight), torch.tensor(1.0))


@dataclass(frozen=True)
class GoalStates:
    """Which stored observations show the goal within ``radius`` moves (Manhattan, in the view) of the
    robot, and their weight.

    ``channel`` is the latest frame's guidance channel. On the path guidance the goal is the cell of value
    2 (``value`` its int8 code). On ``guidance.field`` nothing marks the goal, so it is found as the one
    free cell none of whose four neighbours is closer to the goal: each free cell's shown value is
    ``d(robot) - d(cell)`` (in stored units, exact within the view's inner cells, where no value is
    clipped), every free cell but the goal has a neighbour one move closer (shown one unit higher), and
    static, outside and cut-off cells show ``blocked``, below every free cell's value."""

    channel: int
    field: bool
    value: int  #: the goal's code on the path guidance; on the field, the code of a blocked cell
    half: int
    radius: int
    weight: float

    @classmethod
    def of(cls, world: WorldSettings, steps_per_unit: int, weight: float, radius: int) -> GoalStates:
        fov, field = world.fov, world.guidance.field
        value = -steps_per_unit if field else 2 * steps_per_unit
        return cls(fov.stack * 2 - 1, field, value, fov.size // 2, radius, weight)

    def mask(self, obs: torch.Tensor) -> torch.Tensor:
        """(B,) bool: the goal within Manhattan distance ``radius`` of the centre in ``obs`` (B, C, S, S)."""
        h, r = self.half, self.radius
        if self.field:
            g = obs[:, self.channel, h - r - 1 : h + r + 2, h - r - 1 : h + r + 2].to(torch.int16)
            c = g[:, 1:-1, 1:-1]
            goal = (c > self.value) & (g[:, :-2, 1:-1] < c) & (g[:, 2:, 1:-1] < c)
            goal &= (g[:, 1:-1, :-2] < c) & (g[:, 1:-1, 2:] < c)
        else:
            goal = obs[:, self.channel, h - r : h + r + 1, h - r : h + r + 1] == self.value
        d = torch.arange(-r, r + 1, device=obs.device).abs()
        diamond = (d.unsqueeze(1) + d.unsqueeze(0)) <= r
        return (goal & diamond).flatten(1).any(1)

    def weights(self, obs: torch.Tensor) -> torch.Tensor:
        """(B,) float32 loss weights: ``weight`` on states near the goal, 1 elsewhere."""
        return torch.where(self.mask(obs), torch.tensor(self.weight), torch.tensor(1.0))


def _fit(
    net: nn.Module,
    optimizer: torch.optim.Optimizer,
    obs: torch.Tensor,
    labels: torch.Tensor,
    masks: torch.Tensor | None,
    epochs: int,
    minibatch: int,
    generator: torch.Generator,
    steps_per_unit: int = 2,
    fit_states: int | None = None,
    near: NearStates | None = None,
    cosine: bool = False,
    goal: GoalStates | None = None,
    views: str | None = None,
) -> dict[str, float]:
    """Cross-entropy epochs over the data (int8 observations in units of ``1 / steps_per_unit``); returns
    the last epoch's mean loss and accuracy. Each epoch visits ``fit_states`` states drawn without
    replacement (all M when None or larger). With (M, 5) bool ``labels`` (sets of best actions) the loss
    is minus the log of the set's total probability and a hit is a greedy action in the set. With
    ``near`` and/or ``goal``, each minibatch's loss is the mean weighted by the product of
    :meth:`NearStates.weights` and :meth:`GoalStates.weights` (the returned loss stays the unweighted
    mean, comparable across weights). With ``cosine``, step ``k`` of the fit's
    ``K`` steps runs at ``lr * (1 + cos(pi * k / K)) / 2``, ``lr`` being the optimizer's base rate,
    so the fit ends at a rate near 0; the base rate is back in place when the fit returns. With
    ``views`` (a group of :data:`hybridnav.models.symmetry.GROUPS`), each minibatch is seen in one of
    its views, drawn from ``generator``: observations turned, masks and labels mapped to the turned
    grid's actions (the loss and the accuracy are the turned minibatch's)."""
    m = labels.shape[0] if fit_states is None else min(labels.shape[0], fit_states)
    loss_sum = torch.zeros(())
    hits = torch.zeros((), dtype=torch.int64)
    base = [group["lr"] for group in optimizer.param_groups]
    total = epochs * -(-m // minibatch)
    step = 0
    for _ in range(epochs):
        order = torch.randperm(labels.shape[0], generator=generator, device=labels.device)[:m]
        loss_sum.zero_()
        hits.zero_()
        for i in range(0, m, minibatch):
            idx = order[i : i + minibatch]
            stored = obs[idx]
            x = stored.float().div_(steps_per_unit)
            mask = None if masks is None else masks[idx]
            target = labels[idx]
            if views is not None:
                x, mask, target = _turned(views, x, mask, target, generator)
            logits = masked_scores(net(x), mask)
            if target.dim() == 2:  # a set of equally good actions: maximise its total probability
                if mask is not None:  # of the allowed ones (idle, never masked, when none is)
                    target = target & mask
                    target[:, IDLE] |= ~target.any(1)
                per_state = logits.logsumexp(-1) - logits.masked_fill(~target, -torch.inf).logsumexp(-1)
                loss = per_state.mean()
            elif near is None and goal is None:
                loss = nn.functional.cross_entropy(logits, target)
            else:
                per_state = nn.functional.cross_entropy(logits, target, reduction="none")
                loss = per_state.mean()
            objective = loss
            if near is not None or goal is not None:
                w = near.weights(stored) if near is not None else 1.0
                w = w * goal.weights(stored) if goal is not None else w
                objective = (per_state * w).sum() / w.sum()
            step = _descend(optimizer, objective, base, step, total if cosine else None)
            loss_sum += loss.detach() * idx.numel()
            greedy = logits.detach().argmax(-1)
            if target.dim() == 2:
                hits += target.gather(1, greedy.unsqueeze(1)).sum()
            else:
                hits += (greedy == target).sum()
    for group, lr in zip(optimizer.param_groups, base, strict=True):
        group["lr"] = lr
    return {"loss": float(loss_sum) / m, "accuracy": float(hits) / m}


def _turned(
    group: str, x: torch.Tensor, mask: torch.Tensor | None, target: torch.Tensor, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """A minibatch seen in one view of ``group`` drawn from ``generator``: the observations ``x`` (B, C, S,
    S) turned, and the (B, 5) masks or action sets and the (B,) action ids mapped to the turned grid's
    actions."""
    views = GROUPS[group]
    view = views[int(torch.randint(len(views), (), generator=generator, device=generator.device))]
    index = torch.tensor(action_map(view), device=target.device)  # action a -> the turned grid's id

    def columns(t: torch.Tensor) -> torch.Tensor:  # out[:, index[a]] = t[:, a]
        return torch.empty_like(t).index_copy_(1, index, t)

    target = columns(target) if target.dim() == 2 else index[target]
    return view_grid(x, view), None if mask is None else columns(mask), target


def _anneal(optimizer: torch.optim.Optimizer, base: list[float], step: int, total: int) -> None:
    """Step ``step`` of a fit's ``total`` at ``lr * (1 + cos(pi * step / total)) / 2`` (half a cosine)."""
    scale = 0.5 * (1.0 + math.cos(math.pi * step / total))
    for group, lr in zip(optimizer.param_groups, base, strict=True):
        group["lr"] = lr * scale


def _descend(
    optimizer: torch.optim.Optimizer, objective: torch.Tensor, base: list[float], step: int, total: int | None
) -> int:
    """One gradient step on ``objective``, the rate annealed first (:func:`_anneal`) when the fit has a
    cosine schedule of ``total`` steps (None: constant rate); the index of the next annealed step."""
    optimizer.zero_grad(set_to_none=True)
    objective.backward()
    if total is not None:
        _anneal(optimizer, base, step, total)
        step += 1
    optimizer.step()
    return step


def _window(
    net: RecurrentNetworks,
    trunk: TensorDictModuleBase,
    x: torch.Tensor,
    first: torch.Tensor,
    carried: dict[str, torch.Tensor],
) -> TensorDictBase:
    """The trunk over windows (B, L) of observations ``x`` in TorchRL's recurrent mode, from the
    ``carried`` states (B, 1, memory) (zero where a window opens an episode, ``first[:, 0]``) and from
    zero at every later episode start in ``first`` (B, L) bool."""
    b = first.shape[0]
    td = TensorDict({"observation": x, INIT_KEY: first.unsqueeze(-1)}, batch_size=first.shape)
    keep = (~first[:, 0]).to(torch.float32).view(b, 1, 1)
    for k, h in carried.items():
        state = h.new_zeros(*first.shape, *h.shape[1:])
        state[:, 0] = h * keep  # recurrent mode reads each row's first step (zero after a start)
        td.set(k, state)
    with set_recurrent_mode(True):
        return trunk(td)


def _fit_sequences(
    net: RecurrentNetworks,
    optimizer: torch.optim.Optimizer,
    obs: torch.Tensor,
    labels: torch.Tensor,
    masks: torch.Tensor | None,
    starts: torch.Tensor,
    epochs: int,
    minibatch: int,
    length: int,
    generator: torch.Generator,
    steps_per_unit: int = 2,
    fit_states: int | None = None,
    cosine: bool = False,
    order: str = "shuffled",
) -> dict[str, float]:
    """:func:`_fit` for a recurrent network on rows of each env's steps: obs int8 (R, T, C, S, S),
    labels (R, T), masks (R, T, 5) or None, starts (R, T) bool (the steps that begin an episode).

    Truncated backpropagation through time over windows of ``length`` steps, ``minibatch // length``
    windows (at least one) per gradient step. The cell runs over each window in TorchRL's recurrent mode
    from the state its row's replay carries to the window's start (detached: the gradient stops there)
    and from zero at every episode start. Each epoch replays ``ceil(fit_states / T)`` rows drawn without
    replacement (all R when None or more). ``order`` says how windows form minibatches:

    * ``rows``: a minibatch is rows, replayed from zero along their steps, window after window, each
      starting from the state the previous one ended in (under the weights of that moment);
    * ``shuffled``: the epoch first replays its rows without gradient to store the state at every
      window's start, then draws the windows of all its rows in a random order, each from its stored
      state (the weights of the epoch's start), so a minibatch mixes windows of many rows and times.

    Returns the last epoch's mean loss and accuracy over its steps."""
    rows, steps = labels.shape
    m = rows if fit_states is None else min(rows, -(-fit_states // steps))
    per = max(1, minibatch // length)
    trunk = net.trunk()
    windows = -(-steps // length)
    loss_sum = torch.zeros(())
    hits = torch.zeros((), dtype=torch.int64)
    base = [group["lr"] for group in optimizer.param_groups]
    total = epochs * (-(-m // per) * windows if order == "rows" else -(-m * windows // per))
    step = 0
    offsets = torch.arange(length)

    def gradient_step(out: TensorDictBase, target: torch.Tensor, mask: torch.Tensor | None) -> None:
        nonlocal step, loss_sum, hits
        scores = net.actor_head(out.get(MEMORY_KEY)).flatten(0, 1)
        logits = masked_scores(scores, None if mask is None else mask.flatten(0, 1))
        target = target.flatten()
        loss = nn.functional.cross_entropy(logits, target, ignore_index=-100)  # -100: past a row's end
        step = _descend(optimizer, loss, base, step, total if cosine else None)
        valid = target >= 0
        loss_sum += loss.detach() * valid.sum()
        hits += ((logits.detach().argmax(-1) == target) & valid).sum()

    for _ in range(epochs):
        drawn = torch.randperm(rows, generator=generator, device=labels.device)[:m]
        loss_sum.zero_()
        hits.zero_()
        if order == "rows":
            for i in range(0, m, per):
                idx = drawn[i : i + per]
                carried = {k: torch.zeros(idx.numel(), 1, net.memory_size) for k in net.state_keys}
                for t in range(0, steps, length):
                    window = slice(t, t + length)
                    x = obs[idx, window].float().div_(steps_per_unit)
                    out = _window(net, trunk, x, starts[idx, window], carried)
                    gradient_step(out, labels[idx, window], None if masks is None else masks[idx, window])
                    carried = {k: out.get(("next", k))[:, -1].detach() for k in net.state_keys}
            continue
        # shuffled: the state at every window's start under the epoch's weights, then windows in any order
        stored = {k: torch.zeros(m, windows, 1, net.memory_size) for k in net.state_keys}
        with torch.no_grad():
            for i in range(0, m, per):
                idx = drawn[i : i + per]
                carried = {k: torch.zeros(idx.numel(), 1, net.memory_size) for k in net.state_keys}
                for w, t in enumerate(range(0, steps, length)):
                    for k in net.state_keys:
                        stored[k][i : i + per, w] = carried[k]
                    window = slice(t, t + length)
                    out = _window(
                        net,
                        trunk,
                        obs[idx, window].float().div_(steps_per_unit),
                        starts[idx, window],
                        carried,
                    )
                    carried = {k: out.get(("next", k))[:, -1] for k in net.state_keys}
        pairs = torch.randperm(m * windows, generator=generator, device=labels.device)
        for i in range(0, pairs.numel(), per):
            pick = pairs[i : i + per]
            local, w = pick // windows, pick % windows
            t = (w * length).unsqueeze(1) + offsets  # (B, L) steps, past the row's end in its last window
            valid = t < steps
            t = t.clamp(max=steps - 1)
            r = drawn[local].unsqueeze(1)
            x = obs[r, t].float().div_(steps_per_unit)
            first = starts[r, t] | ~valid  # padding after the row's end: its own episodes, never read back
            carried = {k: stored[k][local, w] for k in net.state_keys}
            out = _window(net, trunk, x, first, carried)
            target = labels[r, t].masked_fill(~valid, -100)
            gradient_step(out, target, None if masks is None else masks[r, t] | ~valid.unsqueeze(-1))
    for group, lr in zip(optimizer.param_groups, base, strict=True):
        group["lr"] = lr
    return {"loss": float(loss_sum) / (m * steps), "accuracy": float(hits) / (m * steps)}


def warm_start(
    net: nn.Module,
    expert: str,
    settings: ImitationSettings,
    world: WorldSettings,
    seed: int,
    device: torch.device,
    log_fn: Callable[[dict[str, float], int], None] | None = None,
) -> dict[str, float]:
    """Train ``net`` (the actor's logits network) to imitate ``expert``; returns the final round's stats.

    Args:
        net: maps observations (B, 2 * N_t, S, S) to logits (B, 5), or a
            :class:`~hybridnav.models.recurrent.RecurrentNetworks` (``model=gru``: its rollouts carry
            each env's state, its fit replays each env's rows, :func:`_fit_sequences`); trained in place.
        expert: a name from :data:`EXPERTS`.
        settings: the ``imitation`` node.
        world: the env settings of the run (the same observation, masks and worlds distribution).
        seed: the run's seed; imitation worlds use ``seed + IMITATION_SEED_OFFSET``.
        log_fn: called with ``({"imitation/...": value}, round)`` after each round.
    """
    if expert not in EXPERTS:
        raise ValueError(
            f"config key 'train.imitation' must be null or one of {list(EXPERTS)}, got {expert!r}"
        )
    check_storable(world)
    steps_per_unit = storage_steps(world)
    env_world = replace(world, seed=seed + IMITATION_SEED_OFFSET)
    if settings.dynamic_density is not None:  # denser traffic: more near encounters per labelled state
        env_world = replace(env_world, env=replace(world.env, dynamic_density=settings.dynamic_density))
    env = GridNavEnv(env_world, num_envs=settings.num_envs, device=device)
    generator = torch.Generator(device=device)
    generator.manual_seed(seed + IMITATION_SEED_OFFSET)
    optimizer = torch.optim.Adam(net.parameters(), lr=settings.lr)
    near = None if settings.near_weight == 1.0 else NearStates.of(world, steps_per_unit, settings.near_weight)
    goal = (
        None
        if settings.goal_weight == 1.0
        else GoalStates.of(world, steps_per_unit, settings.goal_weight, settings.goal_radius)
    )
    recurrent = isinstance(net, RecurrentNetworks)  # model=gru: rows of steps, fitted as sequences
    data = _Gathered(settings.rounds)
    stats: dict[str, float] = {}
    try:
        for r in range(settings.rounds):
            tick = time.perf_counter()
            net.eval()
            *parts, cstats = _collect(
                env,
                expert,
                None if r == 0 else net,
                settings.frames_per_round,
                generator,
                steps_per_unit,
                choices=settings.ties == "any",
                sequences=recurrent,
            )
            data.append(*parts)
            gathered = data.views()
            t_collect = time.perf_counter() - tick
            net.train()
            if recurrent:
                fit = _fit_sequences(
                    net,
                    optimizer,
                    *gathered,
                    settings.epochs,
                    settings.minibatch_size,
                    settings.sequence_length,
                    generator,
                    steps_per_unit,
                    settings.fit_states,
                    cosine=settings.lr_schedule == "cosine",
                    order=settings.sequence_order,
                )
            else:
                fit = _fit(
                    net,
                    optimizer,
                    *gathered,
                    settings.epochs,
                    settings.minibatch_size,
                    generator,
                    steps_per_unit,
                    settings.fit_states,
                    near,
                    cosine=settings.lr_schedule == "cosine",
                    goal=goal,
                    views=settings.symmetry,
                )
            states = gathered[1].shape[0] * (gathered[1].shape[1] if recurrent else 1)
            stats = {
                "imitation/loss": fit["loss"],
                "imitation/accuracy": fit["accuracy"],
                "imitation/rollout_success_rate": cstats["success_rate"],
                "imitation/learner_agreement": cstats["learner_agreement"],
                "imitation/states": float(states),
                "imitation/collect_seconds": t_collect,
                "imitation/fit_seconds": time.perf_counter() - tick - t_collect,
            }
            log.info(
                "imitation round %d/%d (%s drives): %d states, rollout success %.1f%%, accuracy %.3f, "
                "%.0f s collect + %.0f s fit",
                r + 1, settings.rounds, "expert" if r == 0 else "learner", states,
                100 * cstats["success_rate"], fit["accuracy"], stats["imitation/collect_seconds"],
                stats["imitation/fit_seconds"],
            )  # fmt: skip
            if log_fn is not None:
                log_fn(stats, r)
    finally:
        env.close()
    net.eval()
    return stats
