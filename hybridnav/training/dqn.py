"""DQN from TorchRL parts: QValueActor, EGreedyModule, DQNLoss (double DQN), a replay buffer and
target-network updates (HardUpdate or SoftUpdate)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer, TensorSpec
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from hybridnav.config import DQNSettings, ModelSettings
from hybridnav.models import MASK_KEY, NUM_ACTIONS, build_network, greedy_policy, q_actor
from hybridnav.training.optim import check_finite, guarded_step, make_optimizer

# Only what the TD target needs is stored (two observations per transition dominate the memory).
KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
        ("next", "terminated"))  # fmt: skip
# With a masked env the masks too: the TD target's max (or double-DQN argmax) is over allowed actions.
MASK_KEYS = ("action_mask", ("next", "action_mask"))


class DQN:
    """Double DQN on the paper's MLP, epsilon-greedy exploration annealed linearly per frame.

    With ``action_mask`` (the env outputs ``"action_mask"``) the greedy action, the exploration draws
    (uniform over the allowed actions) and the next-state max of the TD target skip masked actions.
    """

    def __init__(
        self,
        settings: DQNSettings,
        model: ModelSettings,
        obs_shape: Sequence[int],
        action_spec: TensorSpec,
        frames_per_batch: int,
        device: torch.device,
        action_mask: bool = False,
    ):
        self.settings = s = settings
        self.name = s.name
        self.device = device
        self.action_mask = action_mask
        self.keys = KEYS + MASK_KEYS if action_mask else KEYS
        self.q_net = build_network(model, obs_shape, NUM_ACTIONS).to(device)
        self.actor = q_actor(self.q_net, action_spec, action_mask)
        self.egreedy = EGreedyModule(
            action_spec,
            eps_init=s.eps_start,
            eps_end=s.eps_end,
            annealing_num_steps=s.eps_frames,
            action_mask_key=MASK_KEY if action_mask else None,
            device=device,
        )
        self.policy = TensorDictSequential(self.actor, self.egreedy)  # the collector's policy
        self.loss = DQNLoss(
            self.actor,
            loss_function=s.loss_function,
            delay_value=True,
            double_dqn=s.double_dqn,
            action_space=action_spec,
        )
        self.loss.make_value_estimator(gamma=s.gamma)
        if s.target_update == "hard":
            self.target_updater = HardUpdate(
                self.loss, value_network_update_interval=s.target_update_interval
            )
        else:
            self.target_updater = SoftUpdate(self.loss, tau=s.tau)
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(s.buffer_size, device=device),
            sampler=RandomSampler(),
            batch_size=s.batch_size,
        )
        self.params = list(self.loss.value_network_params.values(True, True))
        self.optimizer = make_optimizer(s.optimizer, self.params, s.lr)
        self.frames_seen = 0

    @property
    def networks(self) -> tuple[torch.nn.Module, ...]:
        """The trained network (the target network is a copy of its parameters in the loss)."""
        return (self.q_net,)

    def greedy(self):
        """Argmax-of-Q policy sharing the online network's weights (over allowed actions when masked)."""
        return greedy_policy(self.q_net, self.action_mask)

    def on_batch(self, frames: int) -> None:
        """Anneal epsilon by the ``frames`` just collected."""
        self.egreedy.step(frames)

    def set_progress(self, fraction: float) -> None:
        """``fraction`` of the frame budget done (DQN anneals epsilon by frames in :meth:`on_batch`)."""

    @property
    def epsilon(self) -> float:
        return float(self.egreedy.eps)

    def update(self, batch: TensorDictBase, train_actor: bool = True) -> dict[str, float]:
        """Store ``batch`` (N, T) in the replay buffer; after ``learning_starts`` frames run
        ``updates_per_batch`` gradient steps. Returns mean loss and diagnostics. The Q-network is the
        actor: ``train_actor=False`` (a critic-only warm-up) has no meaning here and is refused."""
        if not train_actor:
            raise ValueError("DQN has no separate critic to train alone (train_actor=False is for PPO)")
        s = self.settings
        flat = batch.select(*self.keys).copy().reshape(-1)  # shallow: the caller's batch is left as it was
        flat.set(("next", "reward"), flat.get(("next", "reward")) * s.reward_scale)
        self.buffer.extend(flat)
        self.frames_seen += flat.numel()
        logs = {"train/epsilon": self.epsilon}
        if self.frames_seen < max(s.learning_starts, s.batch_size):
            return logs
        total = torch.zeros((), device=self.device)
        for _ in range(s.updates_per_batch):
            mb = self.buffer.sample()
            loss = self.loss(mb)["loss"]
            guarded_step(self.optimizer, {"loss/td": loss}, self.params, s.max_grad_norm)
            self.target_updater.step()
            total = total + loss.detach()
        mean = total / s.updates_per_batch
        check_finite({"loss": mean}, [self.q_net])
        logs["loss/td"] = float(mean)
        if "chosen_action_value" in batch.keys():  # Q of the actions taken while collecting
            logs["train/q_value"] = float(batch.get("chosen_action_value").mean())
        return logs

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.q_net.state_dict(),
            "target_model": self.loss.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "exploration": self.egreedy.state_dict(),
            "frames_seen": self.frames_seen,
            "target_updates": getattr(self.target_updater, "counter", 0),  # HardUpdate: steps since a copy
        }

    def load_weights(self, payload: dict[str, Any]) -> bool:
        self.q_net.load_state_dict(payload["model"])
        if "target_model" in payload:
            self.loss.load_state_dict(payload["target_model"])
        else:  # an exported model holds the online network only: the target starts as its copy
            self.loss.target_value_network_params.update_(self.loss.value_network_params.detach())
        return True

    def replay_state(self) -> dict[str, Any]:
        """The replay buffer (storage, write position, sampler) as plain tensors and containers."""
        return self.buffer.state_dict()

    def load_replay_state(self, state: dict[str, Any]) -> None:
        self.buffer.load_state_dict(state)

    def load_state_dict(self, payload: dict[str, Any]) -> None:
        self.load_weights(payload)
        self.optimizer.load_state_dict(payload["optimizer"])
        self.egreedy.load_state_dict(payload["exploration"])
        self.frames_seen = int(payload.get("frames_seen", 0))
        if isinstance(self.target_updater, HardUpdate):
            self.target_updater.counter = int(payload.get("target_updates", 0))
