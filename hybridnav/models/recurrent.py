"""A recurrent policy (``model=gru``): an encoder, a TorchRL ``GRUModule`` / ``LSTMModule``, two heads.

The field of view shows only the last ``N_t`` frames around the robot; a recurrent cell lets the policy
keep what it saw before (the corridor it came from, an obstacle that left the window). The networks:

* ``encoder``: the MLP's (or CNN's) layers with ``hidden`` outputs, then ReLU, on ``"observation"``
  (*B, 2*N_t, S, S) float, writing ``"embedding"`` (*B, hidden);
* ``core``: a ``GRUModule`` (``cell=gru``) or ``LSTMModule`` (``cell=lstm``) of ``memory`` units reading
  ``"embedding"``, the recurrent state (:data:`STATE_KEYS`: ``"recurrent_state"`` (*B, 1, memory) for a
  GRU, ``"recurrent_state_h"`` and ``"recurrent_state_c"`` for an LSTM) and ``"is_init"`` (*B, 1) bool
  (True on an episode's first step), writing ``"memory"`` (*B, memory) and the state after the step
  under ``("next", <state key>)``;
* ``actor_head`` (memory -> 5 logits) and ``critic_head`` (memory -> 1 value), sharing encoder and core;
  with ``skip`` both read the cell's output and the embedding side by side (memory + hidden).

Outside TorchRL's recurrent mode (collection, evaluation) every call is one step of a batch of envs: the
state given is zeroed where ``"is_init"`` is True. Inside ``set_recurrent_mode(True)`` (the PPO loss) the
tensordict holds trajectories (B, T): the cell runs over time from the stored state at each row's first
step and restarts from zero at every ``"is_init"``, so it reproduces the states the collector carried.
The collector's env carries the state between steps with :meth:`RecurrentNetworks.env_transforms`
(an ``InitTracker`` and the core's ``TensorDictPrimer``, which zeroes the state of envs that reset).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import Compose, InitTracker, Transform
from torchrl.modules import GRUModule, LSTMModule

from hybridnav.models.cnn import CNN
from hybridnav.models.mlp import MLP

OBS_KEY = "observation"
EMBEDDING_KEY = "embedding"
MEMORY_KEY = "memory"
CELL_KEY = "cell_output"  #: the cell's output where ``skip`` joins it to the embedding under MEMORY_KEY
INIT_KEY = "is_init"
#: ``model.cell`` -> the keys of its recurrent state (each (*B, 1, memory) float)
STATE_KEYS: dict[str, tuple[str, ...]] = {
    "gru": ("recurrent_state",),
    "lstm": ("recurrent_state_h", "recurrent_state_c"),
}
ENCODERS = ("mlp", "cnn")


class _Concat(nn.Module):
    def forward(self, *parts):
        return torch.cat(parts, -1)


class RecurrentNetworks(nn.Module):
    """Encoder -> GRU / LSTM -> actor head (``out_features`` logits) and critic head (1 value).

    Args:
        obs_shape: one observation ``(C, S, S)``.
        out_features: the actor head's outputs (5 logits).
        cell: ``gru`` or ``lstm``.
        encoder: ``mlp`` (:class:`~hybridnav.models.MLP` layers) or ``cnn`` (:class:`~hybridnav.models.CNN`).
        hidden: the encoder's hidden width and output width.
        memory: the cell's hidden state size.
        channels, strides: the CNN encoder's convolutions (``encoder=cnn``).
        skip: the heads read the embedding beside the cell's output (a feed-forward path around the
            cell: the policy starts as good as the encoder alone and the cell adds what it remembers).

    The TensorDict modules built on these networks (:meth:`trunk`, :meth:`logits_module`,
    :meth:`value_module`) share their parameters; the module's ``state_dict`` holds all of them.
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        out_features: int,
        cell: str = "gru",
        encoder: str = "mlp",
        hidden: int = 128,
        memory: int = 128,
        channels: Sequence[int] = (16, 32),
        strides: Sequence[int] = (2, 1),
        skip: bool = False,
    ):
        super().__init__()
        if cell not in STATE_KEYS:
            raise ValueError(f"config key 'model.cell' must be one of {sorted(STATE_KEYS)}, got {cell!r}")
        if encoder not in ENCODERS:
            raise ValueError(f"config key 'model.encoder' must be one of {list(ENCODERS)}, got {encoder!r}")
        self.cell = cell
        self.state_keys = STATE_KEYS[cell]
        self.memory_size = int(memory)
        net = (
            MLP(obs_shape, hidden, hidden=hidden)
            if encoder == "mlp"
            else CNN(obs_shape, hidden, channels=channels, strides=strides, hidden=hidden)
        )
        self.encoder = nn.Sequential(net, nn.ReLU())  # (*B, C, S, S) -> (*B, hidden)
        core = GRUModule if cell == "gru" else LSTMModule
        self.skip = bool(skip)
        self.core = core(
            input_size=hidden,
            hidden_size=memory,
            in_keys=[EMBEDDING_KEY, *self.state_keys, INIT_KEY],
            out_keys=[CELL_KEY if self.skip else MEMORY_KEY, *[("next", k) for k in self.state_keys]],
        )
        features = memory + hidden if self.skip else memory
        self.actor_head = nn.Linear(features, out_features)
        self.critic_head = nn.Linear(features, 1)

    def trunk(self) -> TensorDictSequential:
        """``"observation"``, the state and ``"is_init"`` -> ``"memory"`` (with ``skip``: the cell's output
        and the embedding, concatenated) and ``("next", <state key>)``."""
        encode = TensorDictModule(self.encoder, in_keys=[OBS_KEY], out_keys=[EMBEDDING_KEY])
        if not self.skip:
            return TensorDictSequential(encode, self.core)
        join = TensorDictModule(_Concat(), in_keys=[CELL_KEY, EMBEDDING_KEY], out_keys=[MEMORY_KEY])
        return TensorDictSequential(encode, self.core, join)

    def logits_module(self) -> TensorDictSequential:
        """The trunk, then the actor head: writes ``"logits"`` (*B, 5)."""
        head = TensorDictModule(self.actor_head, in_keys=[MEMORY_KEY], out_keys=["logits"])
        return TensorDictSequential(self.trunk(), head)

    def value_module(self) -> TensorDictSequential:
        """The trunk, then the critic head: writes ``"state_value"`` (*B, 1)."""
        head = TensorDictModule(self.critic_head, in_keys=[MEMORY_KEY], out_keys=["state_value"])
        return TensorDictSequential(self.trunk(), head)

    def env_transforms(self) -> Transform:
        """What the env needs for this policy: ``InitTracker`` (``"is_init"``) and the core's
        ``TensorDictPrimer`` (the state in the env's specs, zeroed for envs that reset)."""
        return Compose(InitTracker(), self.core.make_tensordict_primer())
