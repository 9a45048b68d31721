"""The Gymnasium view (hybridnav.gym): API checks, equality with the TorchRL env, auto-reset, overrides."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from hybridnav.env import GridNavEnv
from hybridnav.gym import ENV_ID, GridNavGymEnv, GridNavVectorEnv

from conftest import settings

# gymnasium.make's passive checker warns that a 3-D float Box "looks like an image": the contract's shape.
pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space is an image:UserWarning")

# Small worlds keep pools cheap: 16 worlds of 12x12 with a few moving obstacles, short episodes.
SMALL = ["map.pool_size=16", "map.height=12", "map.width=12", "env.dynamic_density=0.03", "env.max_steps=40"]


def test_registered_and_check_env_passes():
    env = gymnasium.make(ENV_ID, overrides=SMALL)
    assert isinstance(env.unwrapped, GridNavGymEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # the only warnings allowed: a 3-D float Box "looks like an image" (the contract's (2*N_t, S, S))
    others = [str(w.message) for w in caught if "image" not in str(w.message)]
    assert not others, others
    env.close()


def test_spaces_are_the_envs():
    env = GridNavGymEnv(["map.pool_size=16", "fov.moving_value=2.0", "env.action_mask=static"])
    assert env.observation_space == gymnasium.spaces.Box(-1.0, 2.0, (6, 15, 15), np.float32)
    assert env.action_space == gymnasium.spaces.Discrete(5)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert info["action_mask"].shape == (5,) and info["action_mask"].dtype == bool and info["action_mask"][4]
    _, _, _, _, info = env.step(4)
    assert set(info) == {"success", "collision", "action_mask"}
    env.close()


@pytest.mark.parametrize(
    "extra",
    [
        [],
        ["env.action_mask=shield", "env.collision_ends_episode=false"],
        ["guidance.replan=true", "env.action_mask=static"],
        ["guidance.replan=true", "guidance.observe=false", "env.collision_ends_episode=false"],
        ["guidance.reward=false", "fov.stack=1", "fov.moving_value=2.0", "fov.size=5"],
        ["env=static"],  # no moving obstacles
        ["map.pool_size=2", "env.collision_ends_episode=false"],  # many fresh pools
        # worlds drawing their obstacle counts from a range: inactive slots in every step
        ["env.dynamic_density=[0.0,0.1]", "env.action_mask=shield", "map.pool_size=4"],
    ],
)
def test_single_env_equals_torchrl_env(extra):
    """The compiled single-world step gives the batched env's outputs bit for bit, across resets."""
    overrides = [*SMALL, *extra]
    gym_env = GridNavGymEnv(overrides)
    ref = GridNavEnv(settings(*overrides), num_envs=1)
    ref.set_seed(7)
    td = ref.reset()
    obs, info = gym_env.reset(seed=7)
    np.testing.assert_array_equal(obs, td["observation"][0].numpy())
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(300):
        a = int(rng.integers(0, 5))
        td["action"] = torch.tensor([a])
        nxt = ref.step(td)["next"]
        obs, reward, terminated, truncated, info = gym_env.step(a)
        np.testing.assert_array_equal(obs, nxt["observation"][0].numpy())
        assert reward == float(nxt["reward"][0, 0])
        assert terminated == bool(nxt["terminated"][0, 0])
        assert truncated == bool(nxt["truncated"][0, 0])
        assert info["success"] == bool(nxt["success"][0, 0])
        assert info["collision"] == bool(nxt["collision"][0, 0])
        if gym_env.settings.env.action_mask != "none":
            np.testing.assert_array_equal(info["action_mask"], nxt["action_mask"][0].numpy())
        if terminated or truncated:
            episodes += 1
            td = ref.reset()
            obs, _ = gym_env.reset()
            np.testing.assert_array_equal(obs, td["observation"][0].numpy())
        else:
            td = nxt
    assert episodes >= 2  # the comparison crossed episode boundaries
    gym_env.close()
    ref.close()


def test_reset_seed_is_reproducible():
    env = GridNavGymEnv(SMALL)
    first = [env.reset(seed=3)[0]] + [env.step(a)[0] for a in (0, 3, 1)]
    second = [env.reset(seed=3)[0]] + [env.step(a)[0] for a in (0, 3, 1)]
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    env.close()


def test_vector_env_equals_batched_env_with_auto_reset():
    n = 6
    vec = GridNavVectorEnv(n, SMALL)
    assert vec.single_observation_space.shape == (6, 15, 15)
    assert vec.observation_space.shape == (n, 6, 15, 15)
    assert vec.action_space == gymnasium.spaces.MultiDiscrete([5] * n)
    ref = GridNavEnv(settings(*SMALL), num_envs=n)
    ref.set_seed(11)
    td = ref.reset()
    obs, info = vec.reset(seed=11)
    np.testing.assert_array_equal(obs, td["observation"].numpy())
    assert not info["success"].any() and info["_success"].all()
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(60):
        actions = rng.integers(0, 5, n)
        td["action"] = torch.as_tensor(actions)
        nxt = ref.step(td)["next"]
        done = nxt["done"].view(n).numpy()
        obs, reward, terminated, truncated, info = vec.step(actions)
        assert obs.shape == (n, 6, 15, 15) and obs.dtype == np.float32
        assert reward.shape == (n,) and terminated.dtype == bool and truncated.dtype == bool
        np.testing.assert_array_equal(reward, nxt["reward"].view(n).numpy())
        np.testing.assert_array_equal(terminated, nxt["terminated"].view(n).numpy())
        np.testing.assert_array_equal(truncated, nxt["truncated"].view(n).numpy())
        if done.any():
            ended += int(done.sum())
            np.testing.assert_array_equal(info["_final_observation"], done)
            np.testing.assert_array_equal(info["_final_info"], done)
            for i in range(n):
                if done[i]:
                    np.testing.assert_array_equal(info["final_observation"][i], nxt["observation"][i].numpy())
                    assert info["final_info"][i]["success"] == bool(nxt["success"][i, 0])
                    assert info["final_info"][i]["collision"] == bool(nxt["collision"][i, 0])
                    assert not info["success"][i]  # the top-level info is the new episode's
                    stack = obs[i].reshape(3, 2, 15, 15)
                    assert (stack == stack[0]).all()  # a fresh episode: all frames equal
                else:
                    assert info["final_observation"][i] is None
            # a partial reset of the TorchRL env: envs not reset keep the step's observation
            td = ref.reset(nxt.clone().set("_reset", nxt["done"].clone()))
        else:
            assert "final_observation" not in info
            td = nxt
        np.testing.assert_array_equal(obs, td["observation"].numpy())
        np.testing.assert_array_equal(obs, ref.frames.reshape(n, 6, 15, 15).numpy())  # what the env holds
    assert ended >= n  # several auto-resets happened
    vec.close()
    ref.close()


def test_vector_env_action_mask_and_bad_actions():
    vec = GridNavVectorEnv(3, [*SMALL, "env.action_mask=static"])
    _, info = vec.reset(seed=0)
    assert info["action_mask"].shape == (3, 5) and info["action_mask"][:, 4].all()
    with pytest.raises(ValueError, match="got 5"):
        vec.step(np.array([0, 5, 1]))
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.array([0, 1]))
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1, 2, 3])
    vec.close()


def test_make_applies_overrides():
    env = gymnasium.make(ENV_ID, overrides=["map.pool_size=16", "fov.size=7"])
    obs, _ = env.reset(seed=0)
    assert obs.shape == (6, 7, 7) and env.observation_space.shape == (6, 7, 7)
    assert env.unwrapped.settings.fov.size == 7
    env.close()
    env = gymnasium.make(ENV_ID, overrides=["map.pool_size=16", "env=static", "fov.stack=1"])
    assert env.unwrapped.env.num_obstacles == 0 and env.observation_space.shape == (2, 15, 15)
    env.close()
    vec = gymnasium.make_vec(
        ENV_ID, num_envs=4, vectorization_mode="custom", vector_kwargs={"overrides": SMALL}
    )
    assert isinstance(vec, GridNavVectorEnv) and vec.reset(seed=0)[0].shape == (4, 6, 15, 15)
    vec.close()


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["fov.sizee=7"], "fov.sizee"),
        (["env=nosuch"], "nosuch"),
        (["fov.size=4"], "fov.size"),
        (["fov.size"], "fov.size"),
        ("fov.size=7", "list"),
    ],
)
def test_bad_override_is_a_clear_error(overrides, match):
    with pytest.raises(ValueError, match=match):
        gymnasium.make(ENV_ID, overrides=overrides)


def test_bad_action_is_a_clear_error():
    env = GridNavGymEnv(SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(7)
    with pytest.raises(ValueError, match="action"):
        env.step(1.5)
    env.close()
