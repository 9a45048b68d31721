"""Imitation warm start: the learner clones a batched expert (and fails to with a near-zero step size),
config errors, and a train.py run that warm-starts PPO and records it."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from hybridnav.env import GridNavEnv
from hybridnav.experts import expert_actions
from hybridnav.models import MLP
from hybridnav.models.actors import greedy_policy
from hybridnav.rollout.runner import EvaluationSet
from hybridnav.training import imitation, load_policy, run_settings, train
from hybridnav.training.export import export_model
from hybridnav.training.imitation import ImitationSettings, warm_start

from conftest import IMITATION_WORLDS, compose_cfg


def cloned_success(lr: float, rounds: int = 2, frames: int = 16_384, epochs: int = 4) -> tuple[float, dict]:
    settings = run_settings(compose_cfg(*IMITATION_WORLDS))
    torch.manual_seed(0)
    net = MLP((6, 15, 15), 5, hidden=128)
    im = ImitationSettings(rounds=rounds, frames_per_round=frames, epochs=epochs, num_envs=128, lr=lr)
    stats = warm_start(net, "fov_replan", im, settings.world, seed=0, device=torch.device("cpu"))
    evaluator = EvaluationSet(settings.world, 64, seed=777)
    return evaluator.run(greedy_policy(net)).metrics()["success_rate"], stats


def test_dagger_clones_the_replanner_and_a_frozen_learner_does_not():
    success, stats = cloned_success(1e-3)
    assert stats["imitation/states"] >= 2 * 16_384
    # 33k states are far from converged (the shipped recipe uses 800k), but the signal is clear
    assert stats["imitation/accuracy"] > 0.75
    assert success >= 0.4, f"greedy success {success:.1%} after cloning"
    # the negative control: the same warm start with a near-zero step size, on one short round
    frozen, stats = cloned_success(1e-9, rounds=1, frames=4096, epochs=1)
    assert stats["imitation/accuracy"] < 0.4
    assert frozen < 0.1, f"greedy success {frozen:.1%} with a near-zero learning rate"


def test_collected_states_are_in_step_order_and_do_not_depend_on_the_collector_batch(monkeypatch):
    world = run_settings(compose_cfg(*IMITATION_WORLDS, "env.action_mask=static")).world
    torch.manual_seed(0)
    net = MLP((6, 15, 15), 5, hidden=32)

    def collect(env, learner):  # 21 steps of 16 envs (336 frames, 330 asked for), from a fresh reset
        return imitation._collect(env, "reactive", learner, 330, torch.Generator().manual_seed(3))

    whole_env, split_env = GridNavEnv(world, num_envs=16), GridNavEnv(world, num_envs=16)
    first = GridNavEnv(world, num_envs=16).reset()
    whole = [collect(whole_env, None), collect(whole_env, net)]  # one 336-frame batch per round
    monkeypatch.setattr(imitation, "COLLECT_FRAMES_PER_BATCH", 16 * 5)  # seven 3-step batches per round
    split = [collect(split_env, None), collect(split_env, net)]
    for (obs, labels, masks, stats), (obs2, labels2, masks2, stats2) in zip(whole, split, strict=True):
        assert obs.shape == (336, 6, 15, 15) and obs.dtype == torch.int8 and masks.shape == (336, 5)
        assert torch.equal(obs, obs2) and torch.equal(labels, labels2) and torch.equal(masks, masks2)
        assert stats == stats2 and stats["episodes"] > 0
    obs, _, masks, _ = whole[0]  # step 0 of round 0 comes first: the states of a fresh env's reset
    assert torch.equal(obs[:16], (first.get("observation") * 2).to(torch.int8))
    assert torch.equal(masks[:16], first.get("action_mask"))
    assert whole[0][3]["learner_agreement"] == 1.0  # round 0: the expert drives
    assert whole[1][3]["learner_agreement"] < 1.0  # a DAgger round: the untrained learner drives
    assert not torch.equal(whole[0][0], whole[1][0])  # each round resets onto fresh worlds


def fitted(fit_states: int | None) -> tuple[torch.nn.Module, list[int], dict]:
    """A small MLP fitted for 2 epochs on 1000 random states (minibatch 100), the sizes of the minibatches
    it was shown, and the fit's stats."""
    data = torch.Generator().manual_seed(1)
    obs = torch.randint(-2, 3, (1000, 6, 15, 15), generator=data, dtype=torch.int8)
    labels = torch.randint(0, 5, (1000,), generator=data)
    torch.manual_seed(0)
    net = MLP((6, 15, 15), 5, hidden=16)
    sizes: list[int] = []
    net.register_forward_hook(lambda _m, args, _out: sizes.append(args[0].shape[0]))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    stats = imitation._fit(
        net, optimizer, obs, labels, None, 2, 100, torch.Generator().manual_seed(2), fit_states=fit_states
    )
    return net, sizes, stats


def test_fit_states_caps_the_states_each_epoch_visits():
    _, sizes, stats = fitted(250)
    assert sizes == [100, 100, 50] * 2  # 250 of the 1000 states per epoch
    assert 0.0 <= stats["accuracy"] <= 1.0
    full, sizes, _ = fitted(None)
    assert sizes == [100] * 20
    larger, _, _ = fitted(5000)  # a cap above the data is every state, in the same order
    for a, b in zip(full.parameters(), larger.parameters(), strict=True):
        assert torch.equal(a, b)


def test_gathered_states_are_the_rounds_in_order_held_in_one_buffer():
    g = torch.Generator().manual_seed(4)
    rounds = [
        (
            torch.randint(-3, 4, (6, 2, 3), generator=g, dtype=torch.int8),
            torch.randint(0, 5, (6,), generator=g),
        )
        for _ in range(4)
    ]
    data = imitation._Gathered(rounds=3)
    for r, (obs, lab) in enumerate(rounds[:3]):
        data.append(obs, lab, None)  # sized for three rounds
        all_obs, all_lab, no_mask = data.views()
        assert no_mask is None
        assert torch.equal(all_obs, torch.cat([o for o, _ in rounds[: r + 1]]))
        assert torch.equal(all_lab, torch.cat([lab for _, lab in rounds[: r + 1]]))
        assert all_obs.untyped_storage().data_ptr() == data.buffers[0].untyped_storage().data_ptr()  # a view
    data.append(*rounds[3], None)  # one round more than sized for: the buffers grow
    all_obs, all_lab, _ = data.views()
    assert torch.equal(all_obs, torch.cat([o for o, _ in rounds])) and all_lab.shape == (24,)


def test_near_states_are_those_with_a_moving_obstacle_within_two_moves():
    world = run_settings(compose_cfg(*IMITATION_WORLDS)).world
    near = imitation.NearStates.of(world, steps_per_unit=2, weight=3.0)
    assert (near.channel, near.value, near.half) == (4, 4, 7)  # latest of 3 frames, moving_value 2 in halves
    obs = torch.zeros((5, 6, 15, 15), dtype=torch.int8)
    obs[0, 4, 7 + 1, 7 + 1] = 4  # two moves away (diagonal): near
    obs[1, 4, 7, 7 - 2] = 4  # two moves away (straight): near
    obs[2, 4, 7 + 2, 7 + 1] = 4  # three moves away: not near
    obs[3, 2, 7, 7 + 1] = 4  # next to the robot, but in an older frame: not near
    obs[4, 4, 7, 7 + 1] = 2  # a static cell next to the robot: not near
    assert near.mask(obs).tolist() == [True, True, False, False, False]
    assert near.weights(obs).tolist() == [3.0, 3.0, 1.0, 1.0, 1.0]


def test_near_weight_counts_a_near_state_as_that_many_copies():
    """One full-batch step with near states weighted 3 is the step on the data with each near state
    repeated 3 times and no weights."""
    data = torch.Generator().manual_seed(3)
    obs = torch.randint(-1, 2, (60, 6, 15, 15), generator=data, dtype=torch.int8)
    obs[:20, 4, 7, 8] = 4  # the first 20 states show a moving obstacle next to the robot
    labels = torch.randint(0, 5, (60,), generator=data)
    near = imitation.NearStates(channel=4, value=4, half=7, weight=3.0)
    assert int(near.mask(obs).sum()) == 20

    def one_step(o, lab, weighting):
        torch.manual_seed(0)
        net = MLP((6, 15, 15), 5, hidden=16)
        optimizer = torch.optim.SGD(net.parameters(), lr=0.5)
        imitation._fit(
            net, optimizer, o, lab, None, 1, o.shape[0], torch.Generator().manual_seed(2), near=weighting
        )
        return torch.cat([p.detach().flatten() for p in net.parameters()])

    weighted = one_step(obs, labels, near)
    copies = torch.cat([obs[:20]] * 3 + [obs[20:]]), torch.cat([labels[:20]] * 3 + [labels[20:]])
    repeated = one_step(*copies, None)
    plain = one_step(obs, labels, None)
    assert torch.allclose(weighted, repeated, atol=1e-6)
    assert not torch.allclose(weighted, plain, atol=1e-4)


@pytest.mark.parametrize(
    "guidance",
    [
        ("guidance.replan=true",),  # the path, the goal shown as 2
        ("guidance.replan=true", "guidance.field=true"),  # the field: the goal found as its peak
        ("guidance.replan=true", "guidance.field=true", "guidance.field_goal=true"),
    ],
)
def test_goal_states_are_those_with_the_goal_within_the_radius(guidance):
    """On the expert's own rollouts, GoalStates.mask agrees with the robot's Manhattan distance to its
    goal in every state, for each radius, and the rollouts do come that close."""
    cfg = compose_cfg("map=rooms", "map.pool_size=32", "map.prefetch=false", "seed=5", *guidance)
    world = run_settings(cfg).world
    env = GridNavEnv(world, num_envs=16)
    steps = imitation.storage_steps(world)
    goals = {r: imitation.GoalStates.of(world, steps, weight=2.0, radius=r) for r in (1, 3, 6)}
    td = env.reset()
    seen = dict.fromkeys(goals, 0)
    for _ in range(120):
        stored = (td["observation"] * steps).round().to(torch.int8)
        state = env.state()
        gy, gx = state.goal // env.width, state.goal % env.width
        dist = (state.pos[:, 0] - gy).abs() + (state.pos[:, 1] - gx).abs()
        for r, goal in goals.items():
            assert torch.equal(goal.mask(stored), dist <= r), r
            seen[r] += int((dist <= r).sum())
        td.set("action", expert_actions("field_replan", env, td))
        _, td = env.step_and_maybe_reset(td)
    assert min(seen.values()) > 0, seen


def test_goal_weight_multiplies_near_weight_as_copies():
    """One full-batch step with near states weighted 3 and goal states weighted 2 is the step on the data
    with each near state repeated 3 times, each goal state twice, and a state that is both 6 times."""
    data = torch.Generator().manual_seed(4)
    obs = torch.randint(-1, 2, (60, 6, 15, 15), generator=data, dtype=torch.int8)
    obs[:, 5] = 0  # the latest guidance channel: no goal shown
    obs[:20, 4, 7, 8] = 4  # states 0-19 show a moving obstacle next to the robot
    obs[10:30, 5, 7, 9] = 4  # states 10-29 show the goal (2 in halves) two moves away
    labels = torch.randint(0, 5, (60,), generator=data)
    near = imitation.NearStates(channel=4, value=4, half=7, weight=3.0)
    goal = imitation.GoalStates(channel=5, field=False, value=4, half=7, radius=2, weight=2.0)
    assert goal.mask(obs).tolist() == [False] * 10 + [True] * 20 + [False] * 30

    def one_step(o, lab, **weighting):
        torch.manual_seed(0)
        net = MLP((6, 15, 15), 5, hidden=16)
        optimizer = torch.optim.SGD(net.parameters(), lr=0.5)
        imitation._fit(
            net, optimizer, o, lab, None, 1, o.shape[0], torch.Generator().manual_seed(2), **weighting
        )
        return torch.cat([p.detach().flatten() for p in net.parameters()])

    copies = [3] * 10 + [6] * 10 + [2] * 10 + [1] * 30
    index = torch.repeat_interleave(torch.arange(60), torch.tensor(copies))
    weighted = one_step(obs, labels, near=near, goal=goal)
    assert torch.allclose(weighted, one_step(obs[index], labels[index]), atol=1e-6)
    assert not torch.allclose(weighted, one_step(obs, labels, near=near), atol=1e-4)


def test_cosine_schedule_anneals_each_fit_from_the_base_rate_to_zero_and_restores_it():
    """With ``cosine`` the K optimizer steps of a fit run at lr * (1 + cos(pi k / K)) / 2; the base rate
    is back in place afterwards (the next round starts from it); ``constant`` keeps every step at lr."""
    data = torch.Generator().manual_seed(5)
    obs = torch.randint(-1, 2, (100, 6, 15, 15), generator=data, dtype=torch.int8)
    labels = torch.randint(0, 5, (100,), generator=data)

    def rates(cosine):
        net = MLP((6, 15, 15), 5, hidden=8)
        optimizer = torch.optim.SGD(net.parameters(), lr=0.2)
        seen = []
        optimizer.register_step_pre_hook(lambda opt, *_: seen.append(opt.param_groups[0]["lr"]))
        imitation._fit(
            net, optimizer, obs, labels, None, 3, 32, torch.Generator().manual_seed(1), cosine=cosine
        )
        assert optimizer.param_groups[0]["lr"] == 0.2
        return seen

    total = 3 * 4  # 3 passes of ceil(100 / 32) minibatches
    want = [0.2 * (1 + math.cos(math.pi * k / total)) / 2 for k in range(total)]
    annealed = rates(True)
    assert annealed == pytest.approx(want)
    assert annealed[0] == 0.2 and annealed[-1] < 0.01
    assert rates(False) == [0.2] * total


@pytest.mark.parametrize(
    "overrides, key",
    [
        (["train.imitation=oracle"], "train.imitation"),
        (["train.imitation=reactive", "algo=dqn"], "train.imitation"),
        (["imitation.rounds=0"], "imitation.rounds"),
        (["imitation.lr=-1"], "imitation.lr"),
        (["imitation.dynamic_density=1.5"], "imitation.dynamic_density"),
        (["imitation.fit_states=0"], "imitation.fit_states"),
        (["imitation.near_weight=0"], "imitation.near_weight"),
        (["imitation.goal_weight=-2"], "imitation.goal_weight"),
        (["imitation.goal_radius=0"], "imitation.goal_radius"),
        # with the weight on, the cells around the goal must lie inside the 15 x 15 view
        (["imitation.goal_weight=2", "imitation.goal_radius=7"], "imitation.goal_radius"),
        (["imitation.lr_schedule=linear"], "imitation.lr_schedule"),
        (["imitation.sequence_length=0"], "imitation.sequence_length"),
        # the sequence keys shape a recurrent student's fit only
        (["imitation.sequence_length=8"], "imitation.sequence_length"),
        (["imitation.sequence_order=rows"], "imitation.sequence_order"),
        (["+imitation.bogus=1"], "imitation.bogus"),
    ],
)
def test_bad_imitation_settings_name_the_key(overrides, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        run_settings(compose_cfg(*overrides))


def test_train_with_a_warm_start_records_it(tmp_path):
    cfg = compose_cfg(
        *IMITATION_WORLDS,
        "train.imitation=reactive",
        "imitation.rounds=1",
        "imitation.frames_per_round=2048",
        "imitation.num_envs=64",
        "imitation.critic_warmup_batches=1",
        "train.total_frames=4096",
        "train.num_envs=32",
        "train.frames_per_batch=2048",
        "algo.minibatch_size=512",
        "train.eval_episodes=16",
        "train.eval_image=false",
        "train.progress=lines",
    )
    result = train(cfg, tmp_path / "run")
    assert result.frames == 4096
    payload = torch.load(result.checkpoint, weights_only=True)
    assert payload["config"]["train"]["imitation"] == "reactive"
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "run"))
    events.Reload()
    tags = events.Tags()["scalars"]
    assert "imitation/accuracy" in tags and "time/imitation_seconds" in tags
    # evaluated right after the warm start (frame 0) and at the end
    assert [e.step for e in events.Scalars("eval/success_rate")] == [0, 4096]

    # exported for shipping: the actor and config only, loadable as a greedy policy
    model = tmp_path / "models" / "m.pt"
    export_model(result.checkpoint, model)
    assert model.stat().st_size < result.checkpoint.stat().st_size / 3
    shipped = torch.load(model, weights_only=True)
    assert "optimizer" not in shipped and "critic" not in shipped
    policy, config = load_policy(model)
    reference, _ = load_policy(result.checkpoint)
    obs = torch.rand(8, 6, 15, 15)
    assert torch.equal(
        policy(TensorDict({"observation": obs}, [8]))["action"],
        reference(TensorDict({"observation": obs}, [8]))["action"],
    )
    assert config["train"]["imitation"] == "reactive"


def test_export_refuses_a_file_that_is_not_a_checkpoint(tmp_path):
    bad = tmp_path / "notes.pt"
    bad.write_text("hello")
    with pytest.raises(ValueError, match="notes.pt"):
        export_model(bad, tmp_path / "out.pt")
    assert not (tmp_path / "out.pt").exists()
