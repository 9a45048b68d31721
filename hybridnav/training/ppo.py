"""PPO from TorchRL parts: ProbabilisticActor, ValueOperator, GAE, ClipPPOLoss and a minibatch buffer."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer, TensorSpec
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from hybridnav.config import ModelSettings, PPOSettings
from hybridnav.models import NUM_ACTIONS, build_network, greedy_policy, ppo_actor, ppo_critic
from hybridnav.models.mlp import MLP, MLPHead, fused_first_layers
from hybridnav.models.recurrent import INIT_KEY, MEMORY_KEY, RecurrentNetworks
from hybridnav.training.optim import check_finite, deferred_step, make_optimizer, raise_if_bad

# ClipPPOLoss output keys -> logged names (loss/* are the terms summed into the objective).
LOSS_TERMS = {
    "loss_objective": "loss/objective",
    "loss_critic": "loss/critic",
    "loss_entropy": "loss/entropy",
}
# What ClipPPOLoss reads from a minibatch; the rest of the batch (next observations, ...) is not copied.
# "action_mask" is there only with a masked env (the MaskedCategorical of the actor needs it).
LOSS_KEYS = (
    "observation", "action", "action_log_prob", "advantage", "value_target", "state_value", "action_mask",
)  # fmt: skip
HIDDEN_KEYS = ("hidden_actor", "hidden_critic")  # the fused first layers' outputs, read by the loss
DIAGNOSTICS = {
    "entropy": "train/entropy",
    "clip_fraction": "train/clip_fraction",
    "kl_approx": "train/approx_kl",
}


def orthogonal_init(net: torch.nn.Module, last_gain: float) -> None:
    """Orthogonal weights (gain sqrt(2) for hidden layers, ``last_gain`` for the output layer) and zero
    biases for every Linear / Conv2d of ``net``, the usual PPO initialisation (Engstrom et al., 2020)."""
    layers = [m for m in net.modules() if isinstance(m, (torch.nn.Linear, torch.nn.Conv2d))]
    for i, layer in enumerate(layers):
        torch.nn.init.orthogonal_(layer.weight, gain=last_gain if i == len(layers) - 1 else 2**0.5)
        if layer.bias is not None:
            torch.nn.init.zeros_(layer.bias)


def set_state_values(critic: torch.nn.Module, batch: TensorDictBase) -> None:
    """Write ``"state_value"`` and ``("next", "state_value")`` (the critic on the observations and on the
    next observations) into ``batch``, a collector's batch (..., T) with time last.

    Within a trajectory the next observation of step t *is* the observation of step t + 1, so its value
    is reused; the critic runs again only on the next observations that are not: where the step ended
    an episode (done: the env was reset, step t + 1 is a new episode) and at the batch's last step. That
    is one critic pass over the batch plus one over the episode ends, instead of two full passes, with
    the same values. A batch without a time dimension (1-D) gets two plain passes.
    """
    obs, nxt = batch.get("observation"), batch.get(("next", "observation"))
    value = critic(obs)
    if batch.ndim < 2:
        batch.set("state_value", value)
        batch.set(("next", "state_value"), critic(nxt))
        return
    done = batch.get(("next", "done")).reshape(batch.shape)
    fresh = done.clone()
    fresh[..., -1] = True  # the step after the batch's last one is not in the batch
    next_value = torch.empty_like(value)
    next_value[..., :-1, :] = value[..., 1:, :]
    where = fresh.nonzero(as_tuple=True)
    next_value[where] = critic(nxt[where])
    batch.set("state_value", value)
    batch.set(("next", "state_value"), next_value)


def set_recurrent_state_values(
    critic: TensorDictModuleBase, state_keys: Sequence[str], batch: TensorDictBase
) -> None:
    """:func:`set_state_values` for a recurrent critic (``model=gru``) over a collector's batch (N, T).

    The critic runs over each env's trajectory in recurrent mode, from the state stored at its first
    step and from zero at every ``"is_init"``: the values of the states the collector carried. The next
    value of step t is the value of step t + 1, except where the step ended an episode and at the
    batch's last step: there the critic takes one step on the next observation from the state after
    step t (``("next", <state key>)``), as the policy would have.
    """
    keys = ["observation", INIT_KEY, *state_keys]
    with set_recurrent_mode(True):
        value = critic(batch.select(*keys).copy()).get("state_value")  # (N, T, 1)
    done = batch.get(("next", "done")).reshape(batch.shape)
    fresh = done.clone()
    fresh[..., -1] = True
    next_value = torch.empty_like(value)
    next_value[..., :-1, :] = value[..., 1:, :]
    where = fresh.nonzero(as_tuple=True)
    nxt = batch.get("next")[where]
    step = nxt.select("observation", *state_keys).copy()
    step.set(INIT_KEY, torch.zeros(*step.batch_size, 1, dtype=torch.bool, device=value.device))
    next_value[where] = critic(step).get("state_value")
    batch.set("state_value", value)
    batch.set(("next", "state_value"), next_value)


class PPO:
    """Clipped PPO on the paper's MLP actor and critic.

    One :meth:`update` takes a collected batch (N envs, T steps), computes GAE advantages once, then
    runs ``epochs`` passes of ``frames_per_batch / minibatch_size`` minibatches drawn without
    replacement. With ``action_mask`` (the env outputs ``"action_mask"``) the actor samples from a
    ``MaskedCategorical`` and the loss recomputes log-probs and entropy over the allowed actions.

    With MLPs and ``fuse`` (default) the actor's and critic's first layers run as one matmul per
    minibatch (:func:`~hybridnav.models.mlp.fused_first_layers`); the loss and gradients are those of
    the separate networks. Steps are guarded without a host synchronisation per minibatch
    (:func:`~hybridnav.training.optim.deferred_step`): a non-finite loss or gradient is raised once, at
    the end of the update, and never reaches the parameters.
    """

    def __init__(
        self,
        settings: PPOSettings,
        model: ModelSettings,
        obs_shape: Sequence[int],
        action_spec: TensorSpec,
        frames_per_batch: int,
        device: torch.device,
        action_mask: bool = False,
        fuse: bool = True,
    ):
        self.settings = s = settings
        self.name = s.name
        self.device = device
        self.action_mask = action_mask
        self.actor_net = build_network(model, obs_shape, NUM_ACTIONS).to(device)
        # model=gru: one network holds the encoder, the cell and both heads (actor and critic share them)
        self.recurrent = isinstance(self.actor_net, RecurrentNetworks)
        if self.recurrent:
            self.critic_net = self.actor_net
            self.state_keys = self.actor_net.state_keys
            if s.ortho_init:
                orthogonal_init(self.actor_net.encoder, last_gain=2**0.5)
                orthogonal_init(self.actor_net.actor_head, last_gain=0.01)
                orthogonal_init(self.actor_net.critic_head, last_gain=1.0)
        else:
            self.critic_net = build_network(model, obs_shape, 1).to(device)
            self.state_keys = ()
            if s.ortho_init:
                orthogonal_init(self.actor_net, last_gain=0.01)
                orthogonal_init(self.critic_net, last_gain=1.0)
        self.policy = ppo_actor(self.actor_net, action_spec, action_mask)  # the collector's (sampling) policy
        self.critic = ppo_critic(self.critic_net)
        # GAE reads "state_value" and ("next", "state_value"), which update() writes (set_state_values:
        # the critic on the observations, and on the next observations only at episode ends)
        self.advantage = GAE(gamma=s.gamma, lmbda=s.gae_lambda, value_network=None, average_gae=False)
        # MLPs: the loss runs both first layers as one matmul on each minibatch and its actor and critic
        # start from those hidden layers (same parameters, same maths, one (B, in) @ (in, 2 * hidden)).
        self.fused = fuse and isinstance(self.actor_net, MLP) and isinstance(self.critic_net, MLP)
        if self.fused:
            loss_actor = ppo_actor(MLPHead(self.actor_net), action_spec, action_mask, in_key=HIDDEN_KEYS[0])
            loss_critic = ppo_critic(MLPHead(self.critic_net), in_key=HIDDEN_KEYS[1])
        elif self.recurrent:  # model=gru: the trunk runs once per minibatch (_update_recurrent), then the
            # heads read its "memory": one pass of the cell forward and back for both losses
            self.trunk = self.actor_net.trunk()
            loss_actor = ppo_actor(self.actor_net.actor_head, action_spec, action_mask, in_key=MEMORY_KEY)
            loss_critic = ppo_critic(self.actor_net.critic_head, in_key=MEMORY_KEY)
        else:
            loss_actor, loss_critic = self.policy, self.critic
        self.loss = ClipPPOLoss(
            loss_actor,
            loss_critic,
            clip_epsilon=s.clip_epsilon,
            entropy_bonus=s.entropy_coef > 0,
            entropy_coeff=s.entropy_coef,
            critic_coeff=s.critic_coef,
            loss_critic_type=s.critic_loss,
            normalize_advantage=s.normalize_advantage,
            # the networks are called as they are (no functional copy of their parameters swapped in on
            # every call: the same parameters and gradients, ~0.15 ms less per minibatch), and the
            # critic's explained variance, which nothing logs, is not computed
            functional=False,
            log_explained_variance=False,
        )
        # One draw per epoch: a random permutation of the whole batch (one gather), cut into consecutive
        # minibatches (views): the same minibatches without replacement as one draw per minibatch, with
        # one copy of the data per epoch instead of one tensordict gather per minibatch.
        self.minibatch_size = s.minibatch_size
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(frames_per_batch, device=device),
            sampler=SamplerWithoutReplacement(),
            batch_size=(frames_per_batch // s.minibatch_size) * s.minibatch_size,
        )
        self.minibatches = frames_per_batch // s.minibatch_size
        self._epoch: TensorDictBase | None = None  # one epoch's gathered minibatches, reused (_draw_epoch)
        # each parameter once (model=gru: the actor and the critic are one network)
        self.params = list({id(p): p for n in self.networks for p in n.parameters()}.values())
        self.optimizer = make_optimizer(s.optimizer, self.params, s.lr)

    @property
    def networks(self) -> tuple[torch.nn.Module, ...]:
        """The trained networks (actor, critic; the one shared network for ``model=gru``)."""
        return (self.actor_net,) if self.recurrent else (self.actor_net, self.critic_net)

    def greedy(self):
        """Argmax-of-logits policy sharing the actor's weights (over allowed actions when masked)."""
        return greedy_policy(self.actor_net, self.action_mask)

    def update(self, batch: TensorDictBase, train_actor: bool = True) -> dict[str, float]:
        """One PPO update on ``batch`` (N, T); returns mean loss terms and diagnostics.

        With ``train_actor=False`` only the critic's loss is optimised (the actor is left as it is), as
        after an imitation warm start."""
        s = self.settings
        batch = batch.exclude("logits").copy()  # shallow: the caller's batch is left as it was
        batch.set(("next", "reward"), batch.get(("next", "reward")) * s.reward_scale)
        # train.precision=bf16: the networks round their inputs to it
        dtype = getattr(self.actor_net, "compute_dtype", None)
        if dtype is not None:  # so round the observations once here (the same values autocast would use)
            batch.set("observation", batch.get("observation").to(dtype))  # and gather half the bytes
        with torch.no_grad():
            if self.recurrent:
                set_recurrent_state_values(self.critic, self.state_keys, batch)
            else:
                set_state_values(self.critic_net, batch)
            self.advantage(batch)
        if self.recurrent:
            return self._update_recurrent(batch, train_actor)
        self.buffer.empty()
        self.buffer.extend(batch.select(*LOSS_KEYS, strict=False).reshape(-1))
        m = self.minibatch_size

        def minibatches():
            for _ in range(s.epochs):
                epoch = self._draw_epoch()
                for i in range(self.minibatches):
                    mb = epoch[i * m : (i + 1) * m]
                    if self.fused:
                        hidden = fused_first_layers((self.actor_net, self.critic_net), mb.get("observation"))
                        mb.update(dict(zip(HIDDEN_KEYS, hidden, strict=True)))
                    yield mb

        return self._optimise(minibatches(), train_actor)

    def _update_recurrent(self, batch: TensorDictBase, train_actor: bool) -> dict[str, float]:
        """``model=gru``: the minibatches are whole env trajectories, rows of the batch (N, T) drawn
        without replacement, ``minibatch_size / T`` rows each; the loss replays each row in recurrent
        mode from its stored first state (the states the collector carried), once per minibatch; the
        loss's actor and critic heads read its output. With ``train_actor=False`` the trunk runs without
        gradient: the encoder and the cell, which the actor shares, stay as they are."""
        rows = batch.select(*LOSS_KEYS, INIT_KEY, *self.state_keys, strict=False)  # (N, T)
        n, steps = rows.shape
        per = self.minibatch_size // steps

        def minibatches():
            for _ in range(self.settings.epochs):
                order = torch.randperm(n, device=rows.device)
                for i in range(n // per):
                    mb = rows[order[i * per : (i + 1) * per]]
                    # critic only: the trunk the actor shares stays as it is (its output carries no
                    # gradient), so only the critic's head learns
                    with set_recurrent_mode(True), torch.set_grad_enabled(train_actor):
                        mb = self.trunk(mb)  # writes "memory" (per, T, memory)
                    yield mb  # outside both modes: the loss runs as the caller left them

        return self._optimise(minibatches(), train_actor)

    def _optimise(self, minibatches: Any, train_actor: bool) -> dict[str, float]:
        """The loss and one guarded optimizer step per minibatch; the mean loss terms and diagnostics."""
        s = self.settings
        sums: dict[str, torch.Tensor] = {}
        flags: list[torch.Tensor] = []  # per-step finiteness, checked once after the update (no sync)
        stepped: dict[str, list[torch.Tensor]] = {}
        steps = 0
        for mb in minibatches:
            out = self.loss(mb)
            terms = {k: out[k] for k in LOSS_TERMS if k in out.keys()}
            step_terms = terms if train_actor else {"loss_critic": terms["loss_critic"]}
            flags.append(deferred_step(self.optimizer, step_terms, self.params, s.max_grad_norm))
            for k, v in step_terms.items():
                stepped.setdefault(k, []).append(v.detach())
            for k in (*LOSS_TERMS, *DIAGNOSTICS):
                if k in out.keys():
                    v = out[k].detach().float().mean()
                    sums[k] = sums[k] + v if k in sums else v
            steps += 1
        raise_if_bad(flags, stepped)
        means = {k: v / steps for k, v in sums.items()}
        check_finite({k: v for k, v in means.items() if k in LOSS_TERMS}, [self.actor_net, self.critic_net])
        names = {**LOSS_TERMS, **DIAGNOSTICS}
        logs = {names[k]: float(v) for k, v in means.items()}
        logs["loss/total"] = sum(logs[LOSS_TERMS[k]] for k in LOSS_TERMS if k in means)
        return logs

    def _draw_epoch(self) -> TensorDictBase:
        """The stored batch in the order of one draw of the buffer's sampler (a permutation without
        replacement), gathered into tensors allocated once: the same data as ``self.buffer.sample()``,
        without allocating (and page-faulting) a fresh copy of every observation for every epoch."""
        index, _ = self.buffer.sampler.sample(self.buffer.storage, self.buffer.batch_size)
        stored = self.buffer.storage[:]  # views of the storage
        if (
            self._epoch is None
            or self._epoch.batch_size != index.shape
            or set(self._epoch.keys(True, True)) != set(stored.keys(True, True))
        ):
            self._epoch = stored[: index.numel()].clone()
        for key, src in stored.items(True, True):
            torch.index_select(src, 0, index, out=self._epoch.get(key))
        return self._epoch

    def on_batch(self, frames: int) -> None:
        """Called after every collected batch (PPO anneals by :meth:`set_progress` instead)."""

    def set_progress(self, fraction: float) -> None:
        """``fraction`` of the frame budget done: with ``algo.anneal_lr`` the learning rate falls
        linearly from ``algo.lr`` to 0 over the run (set before each update, so a resumed run continues
        the same schedule)."""
        if self.settings.anneal_lr:
            lr = self.settings.lr * max(0.0, 1.0 - fraction)
            for group in self.optimizer.param_groups:
                group["lr"] = lr

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.actor_net.state_dict(),
            "critic": self.critic_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, payload: dict[str, Any]) -> None:
        self.load_weights(payload)
        self.optimizer.load_state_dict(payload["optimizer"])

    def load_weights(self, payload: dict[str, Any]) -> bool:
        self.actor_net.load_state_dict(payload["model"])
        if "critic" not in payload:  # an exported model holds the actor only
            return False
        self.critic_net.load_state_dict(payload["critic"])
        return True
