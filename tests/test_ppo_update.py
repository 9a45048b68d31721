"""PPO's fused first layers change the cost of an update, not its result."""

from __future__ import annotations

import copy

import torch
from torchrl.collectors import Collector

from hybridnav.env import make_env
from hybridnav.models import action_spec
from hybridnav.training.config import run_settings
from hybridnav.training.ppo import PPO, set_state_values

from conftest import compose_cfg


def _ppo(s, fuse):
    torch.manual_seed(3)
    return PPO(s.algo, s.model, (6, 15, 15), action_spec(), 256, torch.device("cpu"), fuse=fuse)


def test_fused_first_layers_give_the_separate_networks_update():
    cfg = compose_cfg("env=dynamic", "map.pool_size=16", "train.num_envs=16", "algo.minibatch_size=64")
    s = run_settings(cfg)
    fused, plain = _ppo(s, True), _ppo(s, False)
    assert fused.fused and not plain.fused
    for a, b in zip(fused.params, plain.params, strict=True):
        assert torch.equal(a, b)  # same initialisation
    env = make_env(cfg, num_envs=16)
    batch = next(
        iter(
            Collector(
                env,
                fused.policy,
                frames_per_batch=256,
                total_frames=256,
                auto_register_policy_transforms=False,
            )
        )
    )
    logs = []
    for algo in (fused, plain):
        torch.manual_seed(11)  # the same minibatches
        logs.append(algo.update(copy.deepcopy(batch)))
    for a, b in zip(fused.params, plain.params, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    assert not torch.equal(fused.params[0], _ppo(s, True).params[0])  # the update did move the weights
    for key, value in logs[1].items():
        assert abs(logs[0][key] - value) <= 1e-4 * max(1.0, abs(value)), key


def test_state_values_reuse_the_next_steps_value_only_inside_episodes():
    # short episodes (max_steps 5) and a batch of 6 steps: terminations, truncations and the batch's end
    cfg = compose_cfg("env=dynamic", "map.pool_size=16", "train.num_envs=8", "env.max_steps=5")
    s = run_settings(cfg)
    algo = _ppo(s, True)
    env = make_env(cfg, num_envs=8)
    collector = Collector(
        env, algo.policy, frames_per_batch=48, total_frames=48, auto_register_policy_transforms=False
    )
    batch = next(iter(collector))
    collector.shutdown()
    assert batch.shape == (8, 6)
    done = batch.get(("next", "done")).squeeze(-1)
    assert done[:, :-1].any() and (~done[:, :-1]).any()  # both kinds of step occur inside the batch
    with torch.no_grad():
        set_state_values(algo.critic_net, batch)
        want_value = algo.critic_net(batch.get("observation"))
        want_next = algo.critic_net(batch.get(("next", "observation")))
    torch.testing.assert_close(batch.get("state_value"), want_value)
    torch.testing.assert_close(batch.get(("next", "state_value")), want_next)
    # what the reuse relies on: inside an episode the next observation is the next step's observation
    inside = ~done[:, :-1]
    obs, nxt = batch.get("observation"), batch.get(("next", "observation"))
    assert torch.equal(nxt[:, :-1][inside], obs[:, 1:][inside])
    assert not torch.equal(nxt[:, :-1][~inside], obs[:, 1:][~inside])  # after a reset it is not

    flat = batch.reshape(-1)  # no time dimension: both passes in full
    with torch.no_grad():
        set_state_values(algo.critic_net, flat)
    torch.testing.assert_close(flat.get(("next", "state_value")), want_next.reshape(-1, 1))
