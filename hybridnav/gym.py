"""A Gymnasium view of the batched TorchRL env :class:`~hybridnav.env.grid_env.GridNavEnv`.

``import hybridnav.gym`` registers ``hybridnav/GridNav-v0``; then::

    import gymnasium
    import hybridnav.gym  # noqa: F401  (registers the id)

    env = gymnasium.make("hybridnav/GridNav-v0", overrides=["env=dynamic", "guidance=on"])
    vec = hybridnav.gym.GridNavVectorEnv(128, overrides=["env=dynamic"])  # one batched env, N = 128

``overrides`` are Hydra command-line overrides composed against the project's ``conf/`` tree (the same
config ``python train.py <overrides>`` trains on), by :func:`hybridnav.compose`.

**Contract** (the TorchRL env's, see the :class:`~hybridnav.env.grid_env.GridNavEnv` docstring):

* observation: ``Box(float32, (2 * fov.stack, fov.size, fov.size))`` with the env's bounds (low
  ``min(-1, fov.moving_value)``, high ``max(2, fov.moving_value)``), exactly the env's ``"observation"``;
* action: ``Discrete(5)``, 0 up, 1 down, 2 left, 3 right, 4 idle;
* reward: the env's Eq. 1 reward, unscaled;
* ``terminated`` (goal, or a collision when ``env.collision_ends_episode``) and ``truncated``
  (``env.max_steps``) are the env's;
* info: ``success`` and ``collision`` (bool, what the last step did; False after a reset) and, when
  ``env.action_mask != none``, ``action_mask`` (bool (5,), True = allowed, for the state just returned).

Seeding: ``reset(seed=s)`` reseeds the TorchRL env (``GridNavEnv.set_seed(s)``: a fresh pool of worlds
drawn from seed ``s``), so the same seed and actions give the same rollout as the TorchRL env seeded
``s``. ``reset()`` without a seed starts the next episode of the current pool.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.vector import VectorEnv
except ImportError as err:  # the extra is not installed
    raise ImportError(
        f'hybridnav.gym needs gymnasium ({err}): install the extra, pip install "hybridnav[gym]"'
    ) from err

from hybridnav import config
from hybridnav.config import WorldSettings
from hybridnav.env.grid_env import MOVES, GridNavEnv
from hybridnav.env.single import SingleWorld

ENV_ID = "hybridnav/GridNav-v0"
NUM_ACTIONS = len(MOVES)

__all__ = ["ENV_ID", "GridNavGymEnv", "GridNavVectorEnv", "world_settings"]


def world_settings(overrides: Sequence[str] = (), cfg: Any = None) -> WorldSettings:
    """The env settings of ``conf/config.yaml`` composed with Hydra ``overrides``, validated.

    ``cfg`` (a composed config or :class:`~hybridnav.config.WorldSettings`) skips the composition;
    then ``overrides`` must be empty.

    Raises:
        ValueError: ``overrides`` is not a list of strings, an override does not compose (unknown
            group option or key, malformed ``key=value``), or a value is invalid (naming the key).
    """
    if isinstance(overrides, str) or not isinstance(overrides, Sequence):
        raise ValueError(
            f"overrides must be a list of Hydra overrides such as ['env=dynamic'], got {overrides!r}"
        )
    bad = [o for o in overrides if not isinstance(o, str)]
    if bad:
        raise ValueError(f"overrides must be strings such as 'fov.size=7', got {bad[0]!r}")
    if cfg is not None:
        if overrides:
            raise ValueError(f"give either cfg or overrides, not both (overrides {list(overrides)!r})")
        return cfg if isinstance(cfg, WorldSettings) else config.world_settings(cfg)
    from hybridnav import compose

    return config.world_settings(compose(list(overrides)))


def _observation_space(env: GridNavEnv) -> spaces.Box:
    spec = env.observation_spec["observation"]
    low = float(spec.space.low.min())
    high = float(spec.space.high.max())
    return spaces.Box(low=low, high=high, shape=tuple(spec.shape[1:]), dtype=np.float32)


def _np(x: torch.Tensor) -> np.ndarray:
    """A numpy copy of ``x`` (the env's tensors are never handed out)."""
    return x.detach().cpu().numpy().copy()


class GridNavGymEnv(gym.Env[np.ndarray, np.int64]):
    """One grid world as a ``gymnasium.Env``: a CPU :class:`GridNavEnv` with ``num_envs = 1`` underneath.

    Observation, action, reward, ``terminated`` / ``truncated``, info and seeding as in the module
    docstring (the TorchRL env's contract: :class:`~hybridnav.env.grid_env.GridNavEnv`). The env owns
    the settings, the world pool and the generator; each step runs one compiled call over that world
    (:class:`~hybridnav.env.single.SingleWorld`), not a TorchRL step, with the same outputs bit for bit.

    Args:
        overrides: Hydra overrides of ``conf/config.yaml``, e.g. ``["env=static", "fov.size=7"]``.
        cfg: a composed config or ``WorldSettings`` instead of ``overrides``.
        device: must be the CPU (one world gains nothing from an accelerator; use
            :class:`GridNavVectorEnv` for a batch on CUDA).
        render_mode: must be None (no rendering in this view; see :mod:`hybridnav.rendering`).

    Raises:
        ValueError: a bad override or config value (naming it), a ``render_mode`` or a non-CPU device.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        overrides: Sequence[str] = (),
        *,
        cfg: Any = None,
        device: torch.device | str = "cpu",
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode: GridNavGymEnv does not render, got {render_mode!r}")
        self.render_mode = None
        if torch.device(device).type != "cpu":
            raise ValueError(f"device: GridNavGymEnv steps one world on the CPU, got device={device!r}")
        self.settings = world_settings(overrides, cfg)
        self.env = GridNavEnv(self.settings, num_envs=1, device="cpu")
        self.world = SingleWorld(self.env)
        self.observation_space = _observation_space(self.env)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._closed = False

    @staticmethod
    def _info(success: bool, collision: bool, mask: np.ndarray | None) -> dict[str, Any]:
        info: dict[str, Any] = {"success": success, "collision": collision}
        if mask is not None:
            info["action_mask"] = mask
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (the next world of the pool); with ``seed`` reseed the env first.

        Raises:
            ValueError: ``options`` given (none are supported) or a seed that is not an int.
        """
        if options:
            raise ValueError(f"reset: options are not supported, got options={options!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
            raise ValueError(f"reset: seed must be an int or None, got seed={seed!r}")
        super().reset(seed=None if seed is None else int(seed))
        if seed is not None:
            self.env.set_seed(int(seed))
        obs, mask = self.world.reset()
        return obs, self._info(False, False, mask)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step of the env with ``action`` (an int in [0, 5)).

        Raises:
            ValueError: ``action`` is not an integer in [0, 5).
            RuntimeError: called before :meth:`reset`.
        """
        if not self.world.started:
            raise RuntimeError("GridNavGymEnv.step called before reset()")
        if type(action) is not int:  # the common case, a Python int, skips numpy
            a = np.asarray(action)
            if a.shape != () or a.dtype.kind not in "iu":
                raise ValueError(f"action must be an integer in [0, {NUM_ACTIONS}), got action={action!r}")
            action = int(a)
        if not 0 <= action < NUM_ACTIONS:
            raise ValueError(f"action must be an integer in [0, {NUM_ACTIONS}), got action={action!r}")
        obs, reward, terminated, truncated, success, collision, mask = self.world.step(action)
        return obs, reward, terminated, truncated, self._info(success, collision, mask)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.env.close()


class GridNavVectorEnv(VectorEnv):
    """``num_envs`` grid worlds as a ``gymnasium.vector.VectorEnv``: one :class:`GridNavEnv` with batch N.

    Every step is one batched tensor step of the TorchRL env (``step_and_maybe_reset``): no Python loop
    over envs, numpy arrays in and out. Per env the contract is the single env's (module docstring):
    observations ``(N, 2 * fov.stack, S, S)`` float32, rewards ``(N,)`` float64 (the env's float32
    Eq. 1 rewards, exactly), ``terminated`` / ``truncated`` ``(N,)`` bool.

    **Auto-reset** as gymnasium 0.28's ``SyncVectorEnv``: an env whose episode ended in this step is
    reset at once; the returned observation is the new episode's first one, the last one is in
    ``info["final_observation"]`` (an object array, None for envs that did not end, with the mask
    ``info["_final_observation"]``) and that step's info in ``info["final_info"]`` (dicts, mask
    ``"_final_info"``); both keys appear only in steps where some episode ended (building these
    object arrays is the only per-env Python work, and only for the envs that ended). The top-level
    info describes the returned observations: ``success`` / ``collision`` ``(N,)`` bool (False for
    envs just reset) and, when ``env.action_mask != none``, ``action_mask`` ``(N, 5)`` bool; each key
    ``k`` comes with its mask ``_k`` (all True).

    **Seeding**: ``reset(seed=s)`` reseeds the one generator of the batched env (one int for all N
    envs); ``reset()`` resets all envs on the next worlds of the pool.

    Args:
        num_envs: N, the batch size.
        overrides: Hydra overrides of ``conf/config.yaml``.
        cfg: a composed config or ``WorldSettings`` instead of ``overrides``.
        device: torch device of the underlying env.
        max_episode_steps: when not None, the step limit (sets ``env.max_steps``); what
            ``gymnasium.make_vec(..., vectorization_mode="custom")`` passes.
        render_mode: must be None.

    Raises:
        ValueError: a bad ``num_envs``, override or config value (naming it).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        num_envs: int,
        overrides: Sequence[str] = (),
        *,
        cfg: Any = None,
        device: torch.device | str = "cpu",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got num_envs={num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode: GridNavVectorEnv does not render, got {render_mode!r}")
        if max_episode_steps is not None:
            if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int):
                raise ValueError(f"max_episode_steps must be an int or None, got {max_episode_steps!r}")
            overrides = [*overrides, f"env.max_steps={max_episode_steps}"]
        self.render_mode = None
        self.settings = world_settings(overrides, cfg)
        self.env = GridNavEnv(self.settings, num_envs=int(num_envs), device=device)
        super().__init__(int(num_envs), _observation_space(self.env), spaces.Discrete(NUM_ACTIONS))
        self._masked = self.settings.env.action_mask != "none"
        self._td: TensorDictBase | None = None
        self._actions: torch.Tensor | None = None
        self._all = np.ones(self.num_envs, dtype=bool)

    def _infos(self, td: TensorDictBase, success: np.ndarray, collision: np.ndarray) -> dict[str, Any]:
        infos: dict[str, Any] = {
            "success": success,
            "_success": self._all.copy(),
            "collision": collision,
            "_collision": self._all.copy(),
        }
        if self._masked:
            infos["action_mask"] = _np(td.get("action_mask"))
            infos["_action_mask"] = self._all.copy()
        return infos

    def reset_wait(
        self, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all N envs (after reseeding with ``seed``).

        Raises:
            ValueError: ``options`` given, or a seed that is not one int (a list of seeds: one
                generator drives the whole batch).
        """
        if options:
            raise ValueError(f"reset: options are not supported, got options={options!r}")
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
                raise ValueError(
                    f"reset: seed must be one int for the whole batch (one generator drives all "
                    f"{self.num_envs} envs) or None, got seed={seed!r}"
                )
            self.env.set_seed(int(seed))
        td = self.env.reset()
        self._td = td
        n = self.num_envs
        no = np.zeros(n, dtype=bool)
        return _np(td.get("observation")), self._infos(td, no, no.copy())

    def step_async(self, actions: Any) -> None:
        """Store ``actions`` ((N,) integers in [0, 5)) for :meth:`step_wait`.

        Raises:
            ValueError: wrong shape, dtype or range.
            RuntimeError: called before :meth:`reset`.
        """
        if self._td is None:
            raise RuntimeError("GridNavVectorEnv.step called before reset()")
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or a.dtype.kind not in "iu":
            raise ValueError(
                f"actions must be {self.num_envs} integers in [0, {NUM_ACTIONS}) of shape "
                f"({self.num_envs},), got dtype {a.dtype} shape {a.shape}"
            )
        if a.size and (int(a.min()) < 0 or int(a.max()) >= NUM_ACTIONS):
            bad = a[(a < 0) | (a >= NUM_ACTIONS)][0]
            raise ValueError(f"actions must be integers in [0, {NUM_ACTIONS}), got {int(bad)}")
        self._actions = torch.as_tensor(a.astype(np.int64), device=self.env.device)

    def step_wait(self, **kwargs: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One batched step of all N envs, with auto-reset (see the class docstring)."""
        if self._actions is None or self._td is None:
            raise RuntimeError("GridNavVectorEnv.step_wait called without step_async(actions)")
        n = self.num_envs
        td = self._td
        td.set("action", self._actions)
        self._actions = None
        td, root = self.env.step_and_maybe_reset(td)
        nxt = td.get("next")
        self._td = root.exclude("action")
        done_t = nxt.get("done").view(n)
        done = _np(done_t)
        ended_success = _np(nxt.get("success").view(n))
        ended_collision = _np(nxt.get("collision").view(n))
        infos = self._infos(root, ended_success & ~done, ended_collision & ~done)
        if done.any():
            final_obs = np.empty(n, dtype=object)
            final_info = np.empty(n, dtype=object)
            ids = np.flatnonzero(done)
            last = _np(nxt.get("observation")[done_t])
            masks = _np(nxt.get("action_mask")[done_t]) if self._masked else None
            for j, i in enumerate(ids):  # only the envs whose episode ended
                final_obs[i] = last[j]
                info = {"success": bool(ended_success[i]), "collision": bool(ended_collision[i])}
                if masks is not None:
                    info["action_mask"] = masks[j]
                final_info[i] = info
            infos["final_observation"], infos["_final_observation"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
        return (
            _np(root.get("observation")),
            _np(nxt.get("reward").view(n)).astype(np.float64),
            _np(nxt.get("terminated").view(n)),
            _np(nxt.get("truncated").view(n)),
            infos,
        )

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()


if ENV_ID not in gym.envs.registry:
    gym.register(
        id=ENV_ID,
        entry_point="hybridnav.gym:GridNavGymEnv",
        vector_entry_point="hybridnav.gym:GridNavVectorEnv",
        nondeterministic=False,
    )
