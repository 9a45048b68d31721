"""model=gru: the recurrent state is carried by the collector, replayed by PPO, carried by the runner
(the imitation warm start's sequences: tests/test_recurrent_imitation.py)."""

from __future__ import annotations

import copy
import csv

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.modules import set_recurrent_mode

from hybridnav.checkpoint import load_policy
from hybridnav.env import make_env
from hybridnav.models import action_spec, greedy_policy
from hybridnav.rollout.policies import LearnedPolicy
from hybridnav.rollout.runner import EvaluationSet
from hybridnav.training import train
from hybridnav.training.config import run_settings
from hybridnav.training.ppo import PPO, set_recurrent_state_values

from conftest import TINY_RUN, compose_cfg

# short episodes (max_steps 6) and 16-step trajectories: several episode starts in every row
SHORT = [
    "map.height=10",
    "map.width=10",
    "map.pool_size=8",
    "train.num_envs=8",
    "env.max_steps=6",
    "train.frames_per_batch=128",
]
SHORT += ["algo.minibatch_size=64", "model.memory=16", "model.hidden=32"]


_COLLECTED: dict[str, tuple] = {}


def _collected(cell: str):
    """A PPO learner with a fresh ``model=gru`` network and its second collected batch (8, 16), collected
    once per cell (each test gets its own copies)."""
    if cell not in _COLLECTED:
        _COLLECTED[cell] = _collect(cell)
    algo, batch = _COLLECTED[cell]
    return copy.deepcopy(algo), batch.clone()


def _collect(cell: str, batches: int = 2):
    cfg = compose_cfg("model=gru", f"model.cell={cell}", *SHORT)
    s = run_settings(cfg)
    torch.manual_seed(0)
    algo = PPO(s.algo, s.model, (6, 15, 15), action_spec(), 128, torch.device("cpu"))
    env = TransformedEnv(make_env(cfg, num_envs=8), algo.actor_net.env_transforms())
    collector = Collector(
        env,
        algo.policy,
        frames_per_batch=128,
        total_frames=128 * batches,
        auto_register_policy_transforms=False,
    )
    *_, batch = iter(collector)  # the last batch starts mid-episode: its first states are carried ones
    collector.shutdown()
    return algo, batch


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_collector_carries_the_state_and_zeroes_it_at_episode_starts(cell):
    algo, batch = _collected(cell)
    init = batch["is_init"].squeeze(-1)  # (8, 16)
    assert init.any() and (~init).any()
    for key in algo.state_keys:
        state = batch[key].flatten(2)  # (8, 16, layers * memory): the state each step was decided from
        after = batch["next", key].flatten(2)  # the state after each step
        assert (state[init] == 0).all()  # an episode starts from zero
        assert (state[~init].abs().sum(-1) > 0).all()  # and then carries something
        carried = ~init[:, 1:]
        torch.testing.assert_close(state[:, 1:][carried], after[:, :-1][carried], rtol=0, atol=0)
        assert not torch.equal(state[:, 1:][carried], state[:, :-1][carried])  # it changes every step


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_ppo_replays_the_collected_log_probs_from_the_stored_states(cell):
    algo, batch = _collected(cell)
    keys = ["observation", "is_init", *algo.state_keys]
    with torch.no_grad(), set_recurrent_mode(True):
        replay = algo.policy.get_dist(batch.select(*keys).copy()).log_prob(batch["action"])
        # what the loss computes: the trunk over the rows, then the actor head on its memory
        mb = algo.trunk(batch.select(*keys).copy())
        loss_lp = algo.loss.actor_network.get_dist(mb).log_prob(batch["action"])
        stateless = batch.select(*keys).copy()
        for key in algo.state_keys:
            stateless[key] = torch.zeros_like(stateless[key])  # replay without the carried first states
        cold = algo.policy.get_dist(stateless).log_prob(batch["action"])
    torch.testing.assert_close(replay, batch["action_log_prob"], rtol=0, atol=1e-5)
    torch.testing.assert_close(loss_lp, batch["action_log_prob"], rtol=0, atol=1e-5)
    assert (cold - batch["action_log_prob"]).abs().max() > 1e-4  # the first states do matter


def test_recurrent_values_match_the_step_by_step_critic():
    algo, batch = _collected("gru")
    with torch.no_grad():
        set_recurrent_state_values(algo.critic, algo.state_keys, batch)
        one_step = algo.critic(batch.select("observation", "is_init", *algo.state_keys).reshape(-1).copy())
        nxt = batch["next"].select("observation", *algo.state_keys).reshape(-1).copy()
        nxt["is_init"] = torch.zeros(nxt.shape[0], 1, dtype=torch.bool)
        next_one_step = algo.critic(nxt)
    torch.testing.assert_close(
        batch["state_value"].reshape(-1, 1), one_step["state_value"], atol=1e-5, rtol=0
    )
    torch.testing.assert_close(
        batch["next", "state_value"].reshape(-1, 1), next_one_step["state_value"], atol=1e-5, rtol=0
    )


def test_ppo_update_trains_the_shared_recurrent_network():
    algo, batch = _collected("gru")
    before = [p.detach().clone() for p in algo.params]
    logs = algo.update(batch)
    assert all(torch.isfinite(torch.tensor(v)) for v in logs.values())
    assert len(algo.params) == len({id(p) for p in algo.actor_net.parameters()})  # each parameter once
    moved = [not torch.equal(a, b) for a, b in zip(before, algo.params, strict=True)]
    assert all(moved)  # encoder, cell and both heads


def test_critic_only_update_keeps_the_shared_trunk_and_the_actor_head():
    algo, batch = _collected("gru")
    net = algo.actor_net
    kept = {n: p.detach().clone() for n, p in net.named_parameters() if not n.startswith("critic_head")}
    head = [p.detach().clone() for p in net.critic_head.parameters()]
    algo.update(batch, train_actor=False)  # as after an imitation warm start
    for name, p in net.named_parameters():
        if name in kept:
            assert torch.equal(p, kept[name]), f"{name} moved in a critic-only update"
    assert all(not torch.equal(a, b) for a, b in zip(head, net.critic_head.parameters(), strict=True))


def test_learned_policy_carries_the_state_across_steps_and_resets_it_per_episode():
    cfg = compose_cfg("model=gru", *SHORT)
    s = run_settings(cfg)
    torch.manual_seed(0)
    algo = PPO(s.algo, s.model, (6, 15, 15), action_spec(), 128, torch.device("cpu"))
    env = make_env(cfg, num_envs=4)
    td = env.reset()
    policy = LearnedPolicy(greedy_policy(algo.actor_net), "ppo")
    assert policy.state_keys == ("recurrent_state",)
    policy.reset(env, torch.arange(4))
    active = torch.ones(4, dtype=torch.bool)
    policy.act(env, td, active)
    first = policy.state["recurrent_state"].clone()
    assert (first.abs().sum((1, 2)) > 0).all()
    policy.act(env, td, active)  # the same observation, a different state: it is carried
    second = policy.state["recurrent_state"].clone()
    assert not torch.allclose(first, second)
    policy.reset(env, torch.tensor([1]))
    assert bool(policy.is_init[1]) and not bool(policy.is_init[0])
    assert (policy.state["recurrent_state"][1] == 0).all()
    policy.act(env, td, active)
    torch.testing.assert_close(policy.state["recurrent_state"][1], first[1], rtol=0, atol=1e-6)  # from zero
    assert not torch.allclose(policy.state["recurrent_state"][0], first[0])


def _csv_last(path):
    with open(path) as f:
        return float(list(csv.reader(f))[-1][1])


@pytest.mark.parametrize("warm", [None, "reactive"])
def test_train_and_reload_a_gru_checkpoint_give_the_same_greedy_evaluation(tmp_path, warm):
    overrides = [*TINY_RUN, "model=gru", "model.hidden=32", "model.memory=32", "algo.minibatch_size=64"]
    overrides += ["train.total_frames=512", "train.eval_episodes=8", "logger=csv"]
    if warm is not None:  # a sequence warm start first, then the critic-only batches
        overrides += [f"train.imitation={warm}", "imitation.rounds=2", "imitation.frames_per_round=1024"]
        overrides += ["imitation.num_envs=32", "imitation.critic_warmup_batches=1"]
    cfg = compose_cfg(*overrides)
    result = train(cfg, tmp_path)
    policy, config = load_policy(result.checkpoint)  # torch.load(weights_only=True)
    s = run_settings(config)
    evaluator = EvaluationSet(s.world, s.train.eval_episodes, s.seed + s.train.eval_seed_offset)
    metrics = evaluator.run(policy).metrics()
    scalars = tmp_path / "csv" / "scalars" / "eval"
    assert config["train"]["imitation"] == warm
    assert metrics["success_rate"] == result.last_eval_success
    assert metrics["average_steps"] == pytest.approx(_csv_last(scalars / "episode_length.csv"))
    assert metrics["average_reward"] == pytest.approx(_csv_last(scalars / "episode_reward.csv"))


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        # the sequence warm start fits the expert's own action at every step, each weighing the same
        (["train.imitation=fov_replan", "imitation.near_weight=3"], "imitation.near_weight"),
        (["train.imitation=fov_replan", "imitation.goal_weight=2"], "imitation.goal_weight"),
        (["train.imitation=fov_replan", "imitation.ties=any"], "imitation.ties"),
        (["algo=dqn"], "model.name"),
        (["train.collector=multi"], "train.collector"),
        (["train.num_envs=64", "algo.minibatch_size=64"], "algo.minibatch_size"),  # 128-step rows
        (["model.cell=rnn"], "model.cell"),
        (["model.encoder=resnet"], "model.encoder"),
        (["model.memory=0"], "model.memory"),
    ],
)
def test_gru_config_errors_name_the_key(overrides, key):
    with pytest.raises(ValueError, match=rf"'{key}'"):
        run_settings(compose_cfg("model=gru", *overrides))


def test_gru_takes_an_imitation_warm_start():
    field = ["guidance.replan=true", "guidance.field=true"]
    s = run_settings(compose_cfg("model=gru", "train.imitation=field_replan", *field))
    assert s.train.imitation == "field_replan" and s.imitation.sequence_length == 1


def test_skip_heads_read_the_embedding_beside_the_cell_and_old_configs_build_without_it():
    from tensordict import TensorDict

    from hybridnav.models import build_network
    from hybridnav.models.recurrent import CELL_KEY, EMBEDDING_KEY, MEMORY_KEY

    torch.manual_seed(0)
    net = build_network({"name": "gru", "cell": "gru", "encoder": "mlp", "hidden": 8, "memory": 4,
                         "channels": [16, 32], "strides": [2, 1], "skip": True}, (6, 15, 15), 5)  # fmt: skip
    assert net.actor_head.in_features == 12 and net.critic_head.in_features == 12
    td = TensorDict(
        {"observation": torch.rand(3, 6, 15, 15), "is_init": torch.ones(3, 1, dtype=torch.bool)}, [3]
    )
    out = net.trunk()(td)
    assert torch.equal(out[MEMORY_KEY], torch.cat([out[CELL_KEY], out[EMBEDDING_KEY]], -1))
    # a stored gru config from before the key existed builds the plain network
    old = build_network({"name": "gru", "cell": "gru", "encoder": "mlp", "hidden": 8, "memory": 4,
                         "channels": [16, 32], "strides": [2, 1]}, (6, 15, 15), 5)  # fmt: skip
    assert not old.skip and old.actor_head.in_features == 4
