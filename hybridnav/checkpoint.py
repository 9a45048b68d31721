"""Checkpoints: atomic writes, safe loads (``weights_only=True``), and a greedy policy from a file.

Payload (a plain dict of tensors, numbers, strings, lists and dicts; nothing that can run code):

* ``"format"``: :data:`FORMAT_VERSION`;
* ``"algo"``: the algorithm's name, a key of :data:`hybridnav.config.ALGORITHMS`
  (``"ppo"``, ``"ppo_paper"`` or ``"dqn"``);
* ``"model"``: ``state_dict`` of the actor network (PPO) or the online Q-network (DQN), a
  :class:`hybridnav.models.MLP`;
* ``"critic"`` (PPO) / ``"target_model"`` (DQN): the other network;
* ``"optimizer"``: the optimizer's ``state_dict``; ``"exploration"`` (DQN): the epsilon-greedy state;
* ``"frames"``: env steps trained on; ``"batches"``; ``"best_eval_success"``;
* ``"obs_shape"``: one observation's shape, e.g. ``[6, 15, 15]``; ``"num_actions"``: 5;
* ``"config"``: the resolved composed config as a plain dict;
* ``"rng"``: ``{"torch": ByteTensor, "cuda": [ByteTensor, ...]}`` (``cuda`` empty on a CPU run);
* ``"run_state"``: what the next batch depends on besides the above, for an exact resume
  (:mod:`hybridnav.training.run_state`; None with ``train.collector=multi``, absent in older files);
* ``"replay_buffer"`` (DQN's ``last.pt`` with ``train.save_replay_buffer``): the replay buffer's state.

:func:`build_payload` builds exactly this dict; the trainer writes it with :func:`save_checkpoint`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule

from hybridnav.config import ALGORITHMS, EnvSettings, GuidanceSettings, PPOSettings, flatten
from hybridnav.files import write_atomic
from hybridnav.models import NUM_ACTIONS, build_network, greedy_policy, uses_action_mask
from hybridnav.resources import pretrained_path

FORMAT_VERSION = 1
# Config keys added after checkpoints were first written, with the value an older checkpoint (which
# lacks the key) implicitly used. Resume and evaluation compare a stored config through these.
IMPLICIT_DEFAULTS = {
    "env.action_mask": EnvSettings.action_mask,
    "guidance.replan": GuidanceSettings.replan,
    "guidance.field": GuidanceSettings.field,
    "guidance.field_goal": GuidanceSettings.field_goal,
    "fov.moving_value": -1.0,
    "algo.anneal_lr": False,
    "algo.ortho_init": PPOSettings.ortho_init,
}
REQUIRED = ("algo", "model", "config", "frames", "obs_shape")
#: What a model's inputs mean besides their shape: the actor reads ``"action_mask"`` exactly when it was
#: trained with one, and the observation's values and guidance change meaning with these keys.
INPUT_KEYS = (
    "env.action_mask",
    "fov.moving_value",
    "guidance.replan",
    "guidance.field",
    "guidance.field_goal",
)


def config_differences(
    stored: dict[str, Any],
    current: dict[str, Any],
    keys: tuple[str, ...] | None = None,
    skip_nodes: tuple[str, ...] = (),
) -> list[tuple[str, Any, Any]]:
    """The one config-compatibility check: ``(key, stored value, current value)`` for every dotted key
    (of ``keys``, or all of them outside ``skip_nodes``) whose value differs between a checkpoint's stored
    config and ``current``, sorted by key. A key one side lacks reads as its :data:`IMPLICIT_DEFAULTS`
    value (a checkpoint written before the key existed), else as ``"<unset>"``."""

    def flat(config: dict[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in flatten(config).items() if k.split(".")[0] not in skip_nodes}
        return {k: v for k, v in out.items() if keys is None or k in keys}

    then, now = flat(stored), flat(current)
    names = set(then) | set(now) | set(keys or ())
    filled = [(k, then.get(k, _implicit(k)), now.get(k, _implicit(k))) for k in names]
    return sorted((k, a, b) for k, a, b in filled if a != b)


def _implicit(key: str) -> Any:
    return IMPLICIT_DEFAULTS.get(key, "<unset>")


def build_payload(
    *,
    algo: str,
    learner_state: dict[str, Any],
    config: dict[str, Any],
    frames: int,
    batches: int,
    best_eval_success: float | None,
    run_state: dict[str, Any] | None,
    obs_shape: list[int],
    device: torch.device,
    replay_buffer: Any = None,
) -> dict[str, Any]:
    """The checkpoint payload documented above. ``learner_state`` is the learner's ``state_dict()``
    (``model``, ``critic`` / ``target_model``, ``optimizer``, ...); the RNG states are read now."""
    replay = {} if replay_buffer is None else {"replay_buffer": replay_buffer}
    return {
        "format": FORMAT_VERSION,
        "algo": algo,
        **learner_state,
        "config": config,
        "frames": frames,
        "batches": batches,
        "best_eval_success": best_eval_success,
        "run_state": run_state,
        **replay,
        "obs_shape": obs_shape,
        "num_actions": NUM_ACTIONS,
        "rng": {
            "torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state_all() if device.type == "cuda" else [],
        },
    }


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically: a temp file in the same dir, then ``os.replace``.

    A reader never sees a half-written file, and a crash mid-write leaves the previous file intact.
    """
    return write_atomic(path, lambda tmp: torch.save(payload, tmp))


def load_checkpoint(path: str | Path, key: str | None = None) -> dict[str, Any]:
    """Load a checkpoint with ``torch.load(weights_only=True)`` (a file can never run code). ``key``: the
    config key that named the file (``checkpoint``, ``train.init_from``), which every error then names.

    Raises:
        FileNotFoundError: the file does not exist (message names it).
        ValueError: the file is truncated, not a checkpoint, or lacks required entries (names it).
    """
    try:
        return _load_checkpoint(Path(path))
    except (FileNotFoundError, ValueError) as err:
        if key is None:
            raise
        raise type(err)(f"config key '{key}': {err}") from err


def _load_checkpoint(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint file not found: {path}")
    try:
        payload = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as err:  # any failure to parse (UnpicklingError, BadZipFile, KeyError on text, ...)
        # torch's own text for a non-checkpoint advises weights_only=False: wrong for an untrusted file
        raise ValueError(
            f"checkpoint file {path} is truncated or not a hybridnav checkpoint ({type(err).__name__})"
        ) from err
    if not isinstance(payload, dict):
        raise ValueError(f"checkpoint file {path} holds a {type(payload).__name__}, not a checkpoint dict")
    missing = [k for k in REQUIRED if k not in payload]
    if missing:
        raise ValueError(f"checkpoint file {path} is missing entries {missing}; not a hybridnav checkpoint")
    if payload["algo"] not in ALGORITHMS:
        raise ValueError(
            f"checkpoint file {path} has unknown algo {payload['algo']!r} (known: {list(ALGORITHMS)})"
        )
    if payload.get("format", FORMAT_VERSION) > FORMAT_VERSION:
        raise ValueError(
            f"checkpoint file {path} has format {payload['format']}, newer than this code ({FORMAT_VERSION})"
        )
    return payload


def network_from_checkpoint(payload: dict[str, Any], path: str | Path = "<checkpoint>") -> torch.nn.Module:
    """Rebuild the actor (PPO) or Q-network (DQN) stored under ``"model"`` and load its weights."""
    model_cfg = payload["config"].get("model") or {}
    try:
        net = build_network(model_cfg, payload["obs_shape"], int(payload.get("num_actions", NUM_ACTIONS)))
        net.load_state_dict(payload["model"])
    except (KeyError, TypeError, RuntimeError, ValueError) as err:
        raise ValueError(f"checkpoint file {path}: stored model does not match its config: {err}") from err
    return net


def load_policy(path: str | Path, device: torch.device | str = "cpu") -> tuple[TensorDictModule, dict]:
    """A greedy policy and the stored config from a checkpoint file.

    The policy reads ``"observation"`` (N, 2*N_t, S, S) and writes ``"action"`` (N,) int64: the argmax
    of the logits (PPO) or of the Q-values (DQN). A checkpoint trained with ``env.action_mask`` other
    than ``none`` gives the masked argmax, which also reads ``"action_mask"`` (N, 5) bool (the env must
    run with the same ``env.action_mask``). It is in eval mode, on ``device``. A recurrent checkpoint
    (``model=gru``) also reads its recurrent state and ``"is_init"`` and writes the next state under
    ``("next", <state key>)`` (:mod:`hybridnav.models.recurrent`): carry them from step to step, as
    :class:`~hybridnav.rollout.policies.LearnedPolicy` does.
    """
    payload = load_checkpoint(path)
    net = network_from_checkpoint(payload, path).to(device).eval()
    masked = uses_action_mask(payload["config"].get("env") or {})
    return greedy_policy(net, masked), payload["config"]


def load_pretrained(name: str, device: torch.device | str = "cpu") -> tuple[TensorDictModule, dict]:
    """A shipped model by name (``"hybrid"``: ``models/hybrid.pt``), as :func:`load_policy` returns it.

    The file is read with ``weights_only=True``; :func:`hybridnav.resources.pretrained_names` lists
    the names. The policy is greedy, in eval mode, on ``device``; the dict is the config it was
    trained with (its env groups build the env it expects: ``hybridnav.config.world_settings``).

    Raises:
        ValueError: ``name`` is not a shipped model (the message lists the available ones).
    """
    return load_policy(pretrained_path(name), device)
