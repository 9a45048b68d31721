"""train.precision=bf16: the large products run in bfloat16, everything the user keeps stays float32."""

from __future__ import annotations

import copy
import logging

import pytest
import torch
from torchrl.collectors import Collector

from hybridnav.checkpoint import load_checkpoint
from hybridnav.env import make_env
from hybridnav.models import action_spec
from hybridnav.models.cnn import CNN
from hybridnav.models.mlp import MLP, fused_first_layers
from hybridnav.models.precision import full_precision, set_precision
from hybridnav.training import load_policy, train
from hybridnav.training.algorithms import build_algorithm
from hybridnav.training.config import run_settings

from conftest import PPO_TINY, TINY_RUN, compose_cfg

OBS = (6, 15, 15)


def _obs(n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 3, (n, *OBS), generator=g).float() * torch.rand(n, *OBS, generator=g)


@pytest.mark.parametrize("net_cls", [MLP, CNN], ids=["mlp", "cnn"])
def test_bf16_net_outputs_float32_close_to_fp32_with_float32_grads(net_cls):
    torch.manual_seed(0)
    net = net_cls(OBS, 5)
    x = _obs()
    plain = net(x)
    set_precision([net], "bf16")
    assert net.compute_dtype is torch.bfloat16
    mixed = net(x)
    assert mixed.dtype == torch.float32
    assert not torch.allclose(mixed, plain, rtol=0, atol=1e-6)  # bf16 really ran: it rounds
    torch.testing.assert_close(mixed, plain, rtol=5e-2, atol=5e-3)  # and stays close to float32
    mixed.sum().backward()
    assert all(p.dtype == torch.float32 and p.grad.dtype == torch.float32 for p in net.parameters())


def test_bf16_mlp_rounds_the_first_layers_inputs_and_weights():
    torch.manual_seed(0)
    net = MLP(OBS, 5)
    set_precision([net], "bf16")
    x = _obs()
    # the same product with inputs and weights rounded to bfloat16 (float32 accumulation, bf16 result)
    flat = x.reshape(len(x), -1)
    h = (
        (flat.bfloat16().float() @ net.hidden.weight.bfloat16().float().T + net.hidden.bias)
        .bfloat16()
        .float()
    )
    reference = net.out(torch.relu(h))
    torch.testing.assert_close(net(x), reference, rtol=2e-2, atol=2e-3)


def test_bf16_fused_first_layers_equal_each_nets_bf16_layer():
    torch.manual_seed(1)
    nets = [MLP(OBS, 5), MLP(OBS, 1)]
    set_precision(nets, "bf16")
    x = _obs()
    for fused, net in zip(fused_first_layers(nets, x), nets, strict=True):
        assert fused.dtype == torch.float32
        alone = (
            net.hidden.weight.bfloat16() @ x.reshape(len(x), -1).bfloat16().T
        ).T.float() + net.hidden.bias
        torch.testing.assert_close(fused, alone, rtol=2e-2, atol=2e-3)


def test_full_precision_runs_float32_inside_and_restores():
    net = MLP(OBS, 5)
    set_precision([net], "bf16")
    x = _obs()
    with full_precision([net]):
        assert net.compute_dtype is None
        inside = net(x)
    assert net.compute_dtype is torch.bfloat16
    set_precision([net], "fp32")
    torch.testing.assert_close(inside, net(x), rtol=0, atol=0)


def test_unknown_precision_names_the_key():
    with pytest.raises(ValueError, match=r"train\.precision.*fp16"):
        set_precision([MLP(OBS, 5)], "fp16")
    with pytest.raises(ValueError, match=r"train\.precision.*fp16"):
        run_settings(compose_cfg("train.precision=fp16"))


def _algo(precision, seed=3):
    cfg = compose_cfg(
        "env=dynamic", "map.pool_size=16", "train.num_envs=16", "algo.minibatch_size=64",
        "train.frames_per_batch=256", f"train.precision={precision}",
    )  # fmt: skip
    torch.manual_seed(seed)
    return cfg, build_algorithm(run_settings(cfg), OBS, action_spec(), torch.device("cpu"))


def test_bf16_update_moves_the_weights_as_fp32_does():
    cfg, fp32 = _algo("fp32")
    _, bf16 = _algo("bf16")
    assert bf16.actor_net.compute_dtype is torch.bfloat16 and fp32.actor_net.compute_dtype is None
    start = [p.detach().clone() for p in fp32.params]
    for a, b in zip(fp32.params, bf16.params, strict=True):
        assert torch.equal(a, b)
    env = make_env(cfg, num_envs=16)
    collector = Collector(
        env, fp32.policy, frames_per_batch=256, total_frames=256, auto_register_policy_transforms=False
    )
    batch = next(iter(collector))
    for algo in (fp32, bf16):
        torch.manual_seed(11)  # the same minibatches
        algo.update(copy.deepcopy(batch))
    for p0, a, b in zip(start, fp32.params, bf16.params, strict=True):
        assert b.dtype == torch.float32
        da, db = (a - p0).flatten(), (b - p0).flatten()
        assert da.norm() > 0
        # the same step direction and size, up to bfloat16 rounding
        assert torch.nn.functional.cosine_similarity(da, db, dim=0) > 0.95
        assert 0.8 < db.norm() / da.norm() < 1.25
    assert any(not torch.equal(a, b) for a, b in zip(fp32.params, bf16.params, strict=True))
    # the optimizer state is float32 too (a checkpoint of a bf16 run loads into a float32 run)
    for state in bf16.optimizer.state.values():
        assert state["exp_avg"].dtype == torch.float32


def test_an_epoch_is_one_draw_of_the_buffers_sampler():
    cfg, algo = _algo("fp32")
    _, other = _algo("fp32")
    env = make_env(cfg, num_envs=16)
    batch = next(iter(Collector(env, algo.policy, frames_per_batch=256, total_frames=256)))
    for a in (algo, other):
        a.buffer.extend(batch.exclude("logits").reshape(-1))
    torch.manual_seed(5)
    sampled = [other.buffer.sample().clone() for _ in range(2)]  # what buffer.sample() gives, twice
    torch.manual_seed(5)
    drawn = algo._draw_epoch()
    assert (drawn == sampled[0]).all()
    again = algo._draw_epoch()
    assert again is drawn  # the same tensors, refilled
    assert (again == sampled[1]).all()  # with the sampler's next permutation
    assert not (sampled[0]["observation"] == sampled[1]["observation"]).all()


@pytest.mark.parametrize(
    "extra",
    [
        ["algo=ppo", "algo.minibatch_size=128"],
        ["algo=ppo", "algo.minibatch_size=128", "model=cnn"],
        ["algo=dqn", "algo.batch_size=32", "algo.learning_starts=128", "algo.updates_per_batch=2"],
    ],
    ids=["ppo-mlp", "ppo-cnn", "dqn-mlp"],
)
def test_a_bf16_run_trains_and_writes_a_float32_checkpoint(tmp_path, extra, caplog):
    caplog.set_level(logging.INFO, logger="hybridnav.train")
    cfg = compose_cfg(
        *TINY_RUN, "train.total_frames=512", "train.eval_every=256", "train.eval_episodes=2",
        "train.eval_image=false", "train.precision=bf16", *extra,
    )  # fmt: skip
    result = train(cfg, tmp_path)
    assert result.frames == 512
    assert any(" on cpu in bf16, " in r.getMessage() for r in caplog.records)  # the run says how it trains
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert ckpt["config"]["train"]["precision"] == "bf16"
    assert all(v.dtype == torch.float32 for v in ckpt["model"].values() if v.is_floating_point())
    # the checkpoint plays in eval.py's float32 policy
    policy, _ = load_policy(tmp_path / "checkpoints" / "last.pt")
    env = make_env(compose_cfg("map.height=12", "map.width=12", "map.pool_size=8"), num_envs=4)
    td = policy(env.reset())
    assert td["action"].shape == (4,)


def test_a_float32_run_resumes_in_bf16(tmp_path, tiny_run):
    last = tiny_run / "checkpoints" / "last.pt"  # float32, 768 frames
    assert load_checkpoint(last)["config"]["train"]["precision"] == "fp32"
    overrides = [*TINY_RUN, *PPO_TINY, "train.eval_every=0", "train.eval_episodes=2"]
    result = train(
        compose_cfg(*overrides, "train.total_frames=1024", "train.precision=bf16", f"train.resume={last}"),
        tmp_path / "b",
    )
    assert result.frames == 1024
    assert (
        load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")["config"]["train"]["precision"] == "bf16"
    )
