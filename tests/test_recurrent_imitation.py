"""model=gru with train.imitation: the DAgger rollouts carry the learner's state, the data keeps each env's
row of steps, and the fit replays those rows as the cell runs them step by step."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from hybridnav.env import GridNavEnv
from hybridnav.models.actors import greedy_policy
from hybridnav.models.recurrent import RecurrentNetworks
from hybridnav.rollout.policies import LearnedPolicy
from hybridnav.rollout.runner import EvaluationSet
from hybridnav.training import imitation, run_settings
from hybridnav.training.imitation import ImitationSettings, warm_start

from conftest import IMITATION_WORLDS, compose_cfg


def _gru(cell: str = "gru", hidden: int = 32, memory: int = 16) -> RecurrentNetworks:
    torch.manual_seed(0)
    return RecurrentNetworks((6, 15, 15), 5, cell=cell, hidden=hidden, memory=memory)


def test_sequence_data_is_each_envs_row_of_steps_with_its_episode_starts():
    # episodes of at most 6 steps: every row holds several episode starts
    world = run_settings(compose_cfg(*IMITATION_WORLDS, "env.action_mask=static", "env.max_steps=6")).world
    net = _gru()

    def collect(sequences: bool):  # 21 steps of 16 envs from a fresh reset, the untrained GRU driving
        env = GridNavEnv(world, num_envs=16)
        gen = torch.Generator().manual_seed(3)
        return imitation._collect(env, "reactive", net, 330, gen, sequences=sequences)

    obs, labels, masks, starts, stats = collect(True)
    flat_obs, flat_labels, flat_masks, flat_stats = collect(False)
    assert obs.shape == (16, 21, 6, 15, 15) and labels.shape == (16, 21) and masks.shape == (16, 21, 5)
    # the same states as the step-order layout, row by row: the state is carried the same way in both
    assert torch.equal(obs.transpose(0, 1).reshape(-1, 6, 15, 15), flat_obs)
    assert torch.equal(labels.transpose(0, 1).reshape(-1), flat_labels)
    assert torch.equal(masks.transpose(0, 1).reshape(-1, 5), flat_masks)
    assert stats == flat_stats and stats["learner_agreement"] < 1.0
    assert starts[:, 0].all()  # every row begins with the reset
    # every later start follows an episode's end: the episodes that ended before a row's last step
    assert int(starts[:, 1:].sum()) <= stats["episodes"] < int(starts[:, 1:].sum()) + 16
    for row in starts:  # no episode runs past max_steps
        at = torch.nonzero(row).flatten().tolist() + [row.numel()]
        assert max(b - a for a, b in zip(at, at[1:], strict=False)) <= 6


def _step_by_step_logits(net: RecurrentNetworks, obs: torch.Tensor, starts: torch.Tensor) -> torch.Tensor:
    """The logits (R, T, 5) of the cell run one step at a time along each row, its state carried and
    restarted from zero at every episode start (as the rollouts and the evaluation run it)."""
    module = net.logits_module()
    state: dict[str, torch.Tensor] = {}
    out = []
    with torch.no_grad():
        for t in range(obs.shape[1]):
            step_in = {"observation": obs[:, t].float() / 2, "is_init": starts[:, t, None]}
            td = TensorDict(step_in, batch_size=[obs.shape[0]]).update(state)
            step = module(td)
            state = {k: step.get(("next", k)) for k in net.state_keys}
            out.append(step.get("logits"))
    return torch.stack(out, 1)


@pytest.mark.parametrize("order", ["shuffled", "rows"])
@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_sequence_fit_replays_each_row_as_the_cell_runs_it_step_by_step(cell, order):
    net = _gru(cell)
    gen = torch.Generator().manual_seed(1)
    rows, steps = 6, 13  # windows of 4 leave a ragged last one; starts fall inside and on window edges
    obs = torch.randint(-2, 5, (rows, steps, 6, 15, 15), dtype=torch.int8, generator=gen)
    labels = torch.randint(0, 5, (rows, steps), generator=gen)
    masks = torch.rand(rows, steps, 5, generator=gen) < 0.8
    masks.scatter_(-1, labels.unsqueeze(-1), True)  # the expert's action is always allowed
    starts = torch.rand(rows, steps, generator=gen) < 0.2
    starts[:, 0] = True
    starts[0, 4] = starts[1, 8] = True  # a window that opens an episode
    starts[2, 4:] = False  # and a row whose state crosses every window edge
    logits = _step_by_step_logits(net, obs, starts).masked_fill(~masks, float("-inf"))
    expected = torch.nn.functional.cross_entropy(logits.flatten(0, 1), labels.flatten())
    assert torch.isfinite(expected)
    hits = float((logits.argmax(-1) == labels).float().mean())
    for length in (1, 4, steps):
        frozen = torch.optim.SGD(net.parameters(), lr=0.0)  # the replay alone: nothing moves
        fit = imitation._fit_sequences(
            net,
            frozen,
            obs,
            labels,
            masks,
            starts,
            1,
            8,
            length,
            torch.Generator().manual_seed(0),
            order=order,
        )
        assert fit["loss"] == pytest.approx(float(expected), abs=1e-5), f"windows of {length}"
        assert fit["accuracy"] == pytest.approx(hits)
    # the control: replayed from zero at every window start, the loss is another one
    cold = starts.clone()
    cold[:, ::4] = True
    cold_logits = _step_by_step_logits(net, obs, cold).masked_fill(~masks, float("-inf"))
    cold_loss = torch.nn.functional.cross_entropy(cold_logits.flatten(0, 1), labels.flatten())
    assert abs(float(cold_loss) - float(expected)) > 1e-4


@pytest.mark.parametrize("order", ["shuffled", "rows"])
def test_sequence_fit_draws_the_rows_fit_states_asks_for(order):
    net = _gru()
    rows, steps = 10, 8
    obs = torch.zeros(rows, steps, 6, 15, 15, dtype=torch.int8)
    labels = torch.zeros(rows, steps, dtype=torch.long)
    starts = torch.zeros(rows, steps, dtype=torch.bool)
    starts[:, 0] = True
    seen = []
    original = net.actor_head.forward
    net.actor_head.forward = lambda x: seen.append(x.shape[:2]) or original(x)
    opt = torch.optim.SGD(net.parameters(), lr=0.0)
    gen = torch.Generator()
    imitation._fit_sequences(net, opt, obs, labels, None, starts, 2, 12, 4, gen, fit_states=25, order=order)
    # 25 states of 8-step rows: 4 rows an epoch (8 windows of 4 steps), 3 windows per minibatch
    if order == "rows":  # 3 rows at a time, their two windows one after the other
        assert seen == [(3, 4), (3, 4), (1, 4), (1, 4)] * 2
    else:  # any 3 of the 8 windows at a time
        assert seen == [(3, 4), (3, 4), (2, 4)] * 2


def test_gru_warm_start_clones_the_replanner():
    settings = run_settings(compose_cfg(*IMITATION_WORLDS))
    net = _gru(hidden=128, memory=64)
    im = ImitationSettings(rounds=2, frames_per_round=16_384, epochs=4, num_envs=128, lr=1e-3)
    stats = warm_start(net, "fov_replan", im, settings.world, seed=0, device=torch.device("cpu"))
    assert stats["imitation/states"] == 2 * 16_384
    assert stats["imitation/accuracy"] > 0.75
    success = EvaluationSet(settings.world, 64, seed=777).run(LearnedPolicy(greedy_policy(net), "gru"))
    assert success.metrics()["success_rate"] >= 0.4
    # the negative control: a near-zero step size on one short round
    frozen = _gru(hidden=128, memory=64)
    im = ImitationSettings(rounds=1, frames_per_round=4096, epochs=1, num_envs=128, lr=1e-9)
    stats = warm_start(frozen, "fov_replan", im, settings.world, seed=0, device=torch.device("cpu"))
    assert stats["imitation/accuracy"] < 0.4
    result = EvaluationSet(settings.world, 64, seed=777).run(LearnedPolicy(greedy_policy(frozen), "gru"))
    assert result.metrics()["success_rate"] < 0.1
