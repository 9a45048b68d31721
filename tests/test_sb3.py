"""The SB3 adapter (hybridnav.sb3): the vector env's steps as SB3 sees them, seeding, SB3 PPO trains on it."""

from __future__ import annotations

import importlib
import re
import sys

import numpy as np
import pytest
from stable_baselines3 import PPO

from hybridnav.gym import GridNavVectorEnv
from hybridnav.sb3 import SB3VecEnv

# Small worlds, short episodes: 16 worlds of 12x12, episodes end within 20 steps.
SMALL = ["map.pool_size=16", "map.height=12", "map.width=12", "env.dynamic_density=0.03", "env.max_steps=20"]


def test_steps_are_the_vector_envs_in_sb3s_format():
    n = 8
    ref = GridNavVectorEnv(n, overrides=SMALL)
    env = SB3VecEnv(GridNavVectorEnv(n, overrides=SMALL), reward_scale=0.5)
    env.seed(3)
    obs = env.reset()
    ref_obs, _ = ref.reset(seed=3)
    np.testing.assert_array_equal(obs, ref_obs)
    rng = np.random.default_rng(0)
    returns = np.zeros(n)
    ended = truncations = 0
    for _ in range(60):
        actions = rng.integers(0, 5, size=n)
        env.step_async(actions)
        obs, reward, dones, infos = env.step_wait()
        r_obs, r_rew, r_term, r_trunc, r_info = ref.step(actions)
        np.testing.assert_array_equal(obs, r_obs)
        assert reward.dtype == np.float32
        np.testing.assert_array_equal(reward, (r_rew * 0.5).astype(np.float32))
        np.testing.assert_array_equal(dones, r_term | r_trunc)
        returns += r_rew
        for i in range(n):
            if not dones[i]:
                assert infos[i] == {}
                continue
            ended += 1
            truncations += bool(r_trunc[i] and not r_term[i])
            np.testing.assert_array_equal(infos[i]["terminal_observation"], r_info["final_observation"][i])
            assert infos[i]["TimeLimit.truncated"] == bool(r_trunc[i] and not r_term[i])
            assert infos[i]["is_success"] == r_info["final_info"][i]["success"]
            assert infos[i]["episode"]["r"] == pytest.approx(returns[i])  # raw, not scaled
            returns[i] = 0.0
    assert ended == env.episodes and truncations > 0  # episodes ended, some by the step limit
    assert len(env.recent_successes) == min(ended, 100)
    env.close()
    ref.close()


def test_sb3_ppo_trains_on_it_and_logs_its_episodes():
    """The docs' example, on small worlds: SB3 PPO collects and updates, and sees the finished episodes."""
    env = SB3VecEnv(GridNavVectorEnv(8, overrides=SMALL))
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    assert len(model.ep_info_buffer) > 0 and all(e["l"] <= 20 for e in model.ep_info_buffer)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (8,) and set(action.tolist()) <= set(range(5))
    env.close()


def test_bad_arguments_name_the_value():
    with pytest.raises(ValueError, match="GridNavVectorEnv, got int"):
        SB3VecEnv(8)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reward_scale=0"):
        SB3VecEnv(GridNavVectorEnv(2, overrides=SMALL), reward_scale=0)


@pytest.mark.parametrize(
    "module, missing, extra",
    [
        ("hybridnav.sb3", "stable_baselines3", "hybridnav[sb3]"),
        ("hybridnav.gym", "gymnasium", "hybridnav[gym]"),
    ],
)
def test_a_missing_extra_says_which_to_install(monkeypatch, module, missing, extra):
    for name in [m for m in sys.modules if m == missing or m.startswith(missing + ".")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, missing, None)  # `import <missing>` raises ImportError
    for name in ("hybridnav.sb3", module):
        monkeypatch.delitem(sys.modules, name, raising=False)
    with pytest.raises(ImportError, match=re.escape(f'pip install "{extra}"')):
        importlib.import_module(module)
