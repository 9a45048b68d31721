"""The paper's MLP, the small CNN (``model=cnn``), the TorchRL policy modules, and the checkpoint file
contract."""

from __future__ import annotations

import os

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

from hybridnav.checkpoint import (
    load_checkpoint,
    load_policy,
    network_from_checkpoint,
    save_checkpoint,
)
from hybridnav.env import make_env
from hybridnav.models import CNN, MLP, action_spec, build_network, greedy_policy, ppo_actor, q_actor
from hybridnav.training import run_settings, train

CONF = os.path.join(os.path.dirname(__file__), "..", "conf")


def compose_cfg(*overrides: str):
    with initialize_config_dir(config_dir=os.path.abspath(CONF), version_base=None):
        return compose("config", overrides=list(overrides))


def test_mlp_has_the_papers_layers():
    net = build_network({"name": "mlp", "hidden": 128}, (6, 15, 15), 5)
    assert isinstance(net, MLP)
    assert net.hidden.weight.shape == (128, 1350)  # 1350 x 128 in the paper's notation
    assert net.out.weight.shape == (5, 128)
    obs = torch.rand(4, 6, 15, 15)
    assert net(obs).shape == (4, 5)
    # extra leading dims (N, T) are kept, as the collector produces them
    assert net(torch.rand(3, 2, 6, 15, 15)).shape == (3, 2, 5)


def test_mlp_sizes_follow_the_fov_config():
    net = build_network({"name": "mlp", "hidden": 32}, (4, 7, 7), 1)
    assert net.hidden.weight.shape == (32, 4 * 7 * 7)
    assert net(torch.rand(2, 4, 7, 7)).shape == (2, 1)


def test_unknown_model_is_an_error_naming_the_key():
    with pytest.raises(ValueError, match="model.name"):
        build_network({"name": "transformer", "hidden": 8}, (6, 15, 15), 5)


def test_actor_samples_valid_actions_and_greedy_is_argmax():
    torch.manual_seed(0)
    net = MLP((6, 15, 15), 5, hidden=16)
    td = TensorDict({"observation": torch.rand(32, 6, 15, 15)}, [32])
    out = ppo_actor(net, action_spec())(td.clone())
    assert out["action"].dtype == torch.int64 and out["action"].shape == (32,)
    assert ((out["action"] >= 0) & (out["action"] < 5)).all()
    assert out["action_log_prob"].shape == (32,)
    greedy = greedy_policy(net)(td.clone())
    assert torch.equal(greedy["action"], net(td["observation"]).argmax(-1))
    q = q_actor(net, action_spec())(td.clone())
    assert torch.equal(q["action"], greedy["action"])


def _payload(net: MLP, algo: str = "ppo") -> dict:
    return {
        "format": 1,
        "algo": algo,
        "model": net.state_dict(),
        "config": {"model": {"name": "mlp", "hidden": net.hidden.out_features}, "seed": 0},
        "frames": 123,
        "obs_shape": list(net.obs_shape),
        "num_actions": 5,
    }


def test_checkpoint_round_trip_is_atomic(tmp_path):
    net = MLP((6, 15, 15), 5, hidden=8)
    path = save_checkpoint(tmp_path / "ck" / "last.pt", _payload(net))
    assert sorted(os.listdir(tmp_path / "ck")) == ["last.pt"]  # no temp file left behind
    back = load_checkpoint(path)
    assert back["frames"] == 123 and back["algo"] == "ppo"
    assert torch.equal(back["model"]["hidden.weight"], net.hidden.weight)


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_load_policy_is_greedy_on_env_observations(tmp_path, algo):
    torch.manual_seed(1)
    net = MLP((6, 15, 15), 5, hidden=8)
    path = save_checkpoint(tmp_path / "p.pt", _payload(net, algo))
    policy, config = load_policy(path)
    assert config["model"]["hidden"] == 8
    env = make_env(compose_cfg("map.height=12", "map.width=12", "map.pool_size=8"), num_envs=6)
    td = policy(env.reset())
    assert td["action"].dtype == torch.int64 and td["action"].shape == (6,)
    assert torch.equal(td["action"], net(td["observation"]).argmax(-1))
    env.step(td)  # the env accepts the policy's actions


def test_missing_checkpoint_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_checkpoint(tmp_path / "nope.pt")


def test_truncated_checkpoint_names_the_file(tmp_path):
    path = save_checkpoint(tmp_path / "full.pt", _payload(MLP((6, 15, 15), 5, hidden=8)))
    data = path.read_bytes()
    bad = tmp_path / "cut.pt"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.pt"):
        load_checkpoint(bad)


def test_checkpoint_that_would_run_code_is_refused(tmp_path):
    bad = tmp_path / "evil.pt"
    torch.save({"algo": "ppo", "obj": os.path.join}, bad)  # a callable: refused by weights_only
    with pytest.raises(ValueError, match="evil.pt"):
        load_checkpoint(bad)


def test_incomplete_or_foreign_checkpoint_is_refused(tmp_path):
    odd = tmp_path / "odd.pt"
    torch.save({"weights": torch.zeros(3)}, odd)
    with pytest.raises(ValueError, match="odd.pt.*missing"):
        load_checkpoint(odd)
    net = MLP((6, 15, 15), 5, hidden=8)
    wrong = _payload(net)
    wrong["config"]["model"]["hidden"] = 16  # weights do not fit the stored model config
    path = save_checkpoint(tmp_path / "wrong.pt", wrong)
    with pytest.raises(ValueError, match="wrong.pt"):
        load_policy(path)


CNN_CFG = {"name": "cnn", "channels": [16, 32], "strides": [2, 1], "hidden": 128}


def test_cnn_layers_and_shapes_follow_the_config():
    net = build_network(run_settings(compose_cfg("model=cnn")).model, (6, 15, 15), 5)
    assert isinstance(net, CNN)
    convs = [m for m in net.encoder if isinstance(m, torch.nn.Conv2d)]
    assert [c.weight.shape for c in convs] == [(16, 6, 3, 3), (32, 16, 3, 3)]
    assert [c.stride for c in convs] == [(2, 2), (1, 1)]
    assert net.hidden.weight.shape == (128, 32 * 8 * 8)  # 15 x 15 -> 8 x 8 after the stride-2 conv
    assert net.out.weight.shape == (5, 128)
    assert sum(p.numel() for p in net.parameters()) == 268_437
    assert net(torch.rand(4, 6, 15, 15)).shape == (4, 5)
    assert net(torch.rand(3, 2, 6, 15, 15)).shape == (3, 2, 5)  # leading (N, T) dims are kept
    critic = build_network({**CNN_CFG, "channels": [8, 8, 8], "strides": [1, 2, 2]}, (2, 7, 7), 1)
    assert critic.hidden.in_features == 8 * 2 * 2  # 7 -> 7 -> 4 -> 2
    assert critic(torch.rand(5, 2, 7, 7)).shape == (5, 1)


def test_cnn_is_translation_aware_not_a_flattening_of_the_input():
    torch.manual_seed(0)
    net = CNN((6, 15, 15), 5, channels=(4,), strides=(1,), hidden=8)
    x = torch.zeros(1, 6, 15, 15)
    x[0, 0, 3, 3] = 1.0
    shifted = torch.roll(x, shifts=(1, 1), dims=(2, 3))
    feats, feats_shifted = net.encoder(x), net.encoder(shifted)
    assert torch.allclose(torch.roll(feats, shifts=(1, 1), dims=(2, 3)), feats_shifted)  # equivariant


@pytest.mark.parametrize(
    "overrides, key",
    [
        (["model=cnn", "model.channels=[]"], "model.channels"),
        (["model=cnn", "model.channels=[16,0]"], r"model.channels\[1\]"),
        (["model=cnn", "model.strides=[2]"], "model.strides"),
        (["model=cnn", "model.strides=[2,3]"], r"model.strides\[1\]"),
        (["model=cnn", "model.hidden=0"], "model.hidden"),
        (["+model.channels=[8]"], "model.channels"),  # cnn keys under mlp
        (["model.name=resnet"], "model.name"),
    ],
)
def test_bad_model_values_name_the_key(overrides, key):
    with pytest.raises(ValueError, match=key):
        run_settings(compose_cfg(*overrides))


def test_cnn_checkpoint_round_trip(tmp_path):
    torch.manual_seed(2)
    net = build_network(CNN_CFG, (6, 15, 15), 5)
    payload = {**_payload(MLP((6, 15, 15), 5, hidden=8)), "model": net.state_dict()}
    payload["config"] = {"model": dict(CNN_CFG), "seed": 0}
    path = save_checkpoint(tmp_path / "cnn.pt", payload)
    back = network_from_checkpoint(load_checkpoint(path), path)
    assert isinstance(back, CNN) and (back.channels, back.strides) == ((16, 32), (2, 1))
    obs = torch.rand(7, 6, 15, 15)
    assert torch.equal(back(obs), net(obs))
    policy, config = load_policy(path)
    assert config["model"]["name"] == "cnn"
    assert torch.equal(policy(TensorDict({"observation": obs}, [7]))["action"], net(obs).argmax(-1))
    wrong = {**payload, "config": {"model": {**CNN_CFG, "channels": [8, 32]}, "seed": 0}}
    with pytest.raises(ValueError, match="wrong.pt"):
        load_policy(save_checkpoint(tmp_path / "wrong.pt", wrong))


TINY = [
    "map.height=10",
    "map.width=10",
    "map.pool_size=8",
    "map.pool_reuse=4",
    "train.total_frames=256",
    "train.num_envs=16",
    "train.frames_per_batch=256",
    "train.eval_every=0",
    "train.eval_episodes=2",
    "train.eval_image=false",
    "train.num_threads=1",
    "train.progress=lines",
]


@pytest.mark.parametrize(
    "algo",
    [
        ["algo=ppo", "algo.minibatch_size=128"],
        ["algo=dqn", "algo.batch_size=32", "algo.learning_starts=128", "algo.updates_per_batch=2"],
    ],
    ids=["ppo", "dqn"],
)
def test_cnn_trains_end_to_end_and_its_checkpoint_loads(tmp_path, algo):
    train(compose_cfg(*TINY, "model=cnn", *algo), tmp_path)
    ckpt = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert ckpt["frames"] == 256 and ckpt["config"]["model"] == CNN_CFG
    steps = ckpt["optimizer"]["state"][0]["step"].item()
    assert steps == (4 * 2 if algo[0] == "algo=ppo" else 2)  # 4 epochs x 2 minibatches / 2 DQN updates
    net = network_from_checkpoint(ckpt)
    assert isinstance(net, CNN)
    fresh = build_network(CNN_CFG, (6, 15, 15), 5)
    assert set(net.state_dict()) == set(fresh.state_dict())
    policy, _ = load_policy(tmp_path / "checkpoints" / "last.pt")
    env = make_env(compose_cfg("map.height=12", "map.width=12", "map.pool_size=8"), num_envs=4)
    td = policy(env.reset())
    assert td["action"].shape == (4,)
    env.step(td)


def test_the_masked_argmax_picks_the_best_allowed_action():
    from hybridnav.models.actors import masked_argmax

    scores = torch.tensor([[1.0, 5.0, 3.0], [4.0, 0.0, 2.0]])
    assert masked_argmax(scores).tolist() == [1, 0]
    mask = torch.tensor([[True, False, True], [False, True, True]])
    assert masked_argmax(scores, mask).tolist() == [2, 2]
