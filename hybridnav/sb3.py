"""The batched env as a stable-baselines3 ``VecEnv``: :class:`SB3VecEnv` over ``GridNavVectorEnv``.

Needs the ``sb3`` extra (``pip install "hybridnav[sb3]"``: gymnasium and stable-baselines3)::

    from stable_baselines3 import PPO
    from hybridnav.gym import GridNavVectorEnv
    from hybridnav.sb3 import SB3VecEnv

    env = SB3VecEnv(GridNavVectorEnv(64, overrides=["env=dynamic", "guidance=on"]))
    model = PPO("MlpPolicy", env, n_steps=32).learn(total_timesteps=20_000)

Every SB3 step is one batched tensor step of the TorchRL env (no Python loop over envs, except over the
envs whose episode just ended, to build their info dicts).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as err:  # the extra is not installed
    raise ImportError(
        f'hybridnav.sb3 needs stable-baselines3 ({err}): install the extra, pip install "hybridnav[sb3]"'
    ) from err

from hybridnav.gym import GridNavVectorEnv

__all__ = ["SB3VecEnv"]


class SB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` API over a :class:`~hybridnav.gym.GridNavVectorEnv` (one batched step per call).

    Converts gymnasium 0.28's batched auto-reset infos into SB3's list of per-env dicts. The dict of an
    env whose episode ended in this step holds ``terminal_observation`` (its last observation, which
    SB3 bootstraps from on truncation), ``TimeLimit.truncated`` (truncated and not terminated),
    ``is_success`` (reached the goal) and ``episode`` (``r``: the raw return, ``l``: the length,
    ``success``), which SB3 logs as ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean``; the dicts of
    the other envs are empty. Observations are the env's ``(N, 2 * fov.stack, S, S)`` float32, rewards
    ``(N,)`` float32, dones ``(N,)`` bool.

    Args:
        venv: the batched Gymnasium vector env.
        reward_scale: rewards handed to SB3 are multiplied by it (as ``algo.reward_scale`` scales the
            rewards of our PPO's loss); the ``episode`` returns stay raw.

    Attributes:
        episodes: episodes finished since construction.
        recent_successes: success (1.0 / 0.0) of the last 100 finished episodes, oldest first.

    Raises:
        ValueError: ``venv`` is not a ``GridNavVectorEnv``, or ``reward_scale`` is not a positive number.
    """

    def __init__(self, venv: GridNavVectorEnv, reward_scale: float = 1.0) -> None:
        if not isinstance(venv, GridNavVectorEnv):
            raise ValueError(f"venv must be a hybridnav.gym.GridNavVectorEnv, got {type(venv).__name__}")
        if isinstance(reward_scale, bool) or not isinstance(reward_scale, int | float) or reward_scale <= 0:
            raise ValueError(f"reward_scale must be a positive number, got reward_scale={reward_scale!r}")
        self.venv = venv
        self.reward_scale = float(reward_scale)
        n = venv.num_envs
        self._ret = np.zeros(n, dtype=np.float64)  # (N,) return of the running episodes
        self._len = np.zeros(n, dtype=np.int64)  # (N,) steps of the running episodes
        self._actions: np.ndarray | None = None
        self.episodes = 0
        self.recent_successes: deque[float] = deque(maxlen=100)
        super().__init__(n, venv.single_observation_space, venv.single_action_space)

    def reset(self) -> np.ndarray:
        """Reset all N envs; after ``seed(s)`` (SB3's ``PPO(seed=s)`` calls it) reseed with ``s`` first."""
        seed = self._seeds[0]  # one generator drives the whole batch: the first env's seed seeds it
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()
        self._ret[:] = 0.0
        self._len[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("SB3VecEnv.step_wait called without step_async(actions)")
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        self._ret += reward
        self._len += 1
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):  # SB3 wants one dict per env; only ended envs carry data
            success = bool(info["final_info"][i]["success"])
            infos[i] = {
                "terminal_observation": info["final_observation"][i],
                "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                "is_success": success,
                "episode": {"r": float(self._ret[i]), "l": int(self._len[i]), "success": success},
            }
            self.recent_successes.append(float(success))
        self.episodes += int(dones.sum())
        self._ret[dones] = 0.0
        self._len[dones] = 0
        return obs, (reward * self.reward_scale).astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The attribute of the one batched env, repeated for each index."""
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise NotImplementedError("SB3VecEnv: one batched env, no per-env attributes")

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        raise NotImplementedError("SB3VecEnv: one batched env, no per-env methods")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))
