"""eval.symmetry: a network's scores averaged over the mirrored and turned views of its observation."""

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from hybridnav.checkpoint import build_payload, load_checkpoint, save_checkpoint
from hybridnav.env.grid_env import DOWN, IDLE, LEFT, MOVES, RIGHT, UP
from hybridnav.evaluation import evaluate, load_learned_policy
from hybridnav.evaluation.report import label_of
from hybridnav.models import build_network
from hybridnav.models.symmetry import GROUPS, SymmetricScores, action_map, view_grid
from hybridnav.models.symmetry import MOVES as SYMMETRY_MOVES
from hybridnav.resources import pretrained_path

from conftest import compose_cfg, compose_eval

VIEWS = GROUPS["dihedral"]


def test_the_symmetry_module_reads_the_env_s_action_order():
    assert SYMMETRY_MOVES == MOVES


@pytest.mark.parametrize("view", VIEWS)
def test_each_view_turns_the_moves_as_it_turns_the_grid(view):
    index = action_map(view)
    assert sorted(index) == list(range(5)) and index[IDLE] == IDLE
    for action, (dr, dc) in enumerate(MOVES):
        grid = torch.zeros(5, 5)
        grid[2 + dr, 2 + dc] = 1.0  # the cell the move leads to, around the centre (2, 2)
        r, c = divmod(int(view_grid(grid, view).argmax()), 5)
        assert (r - 2, c - 2) == MOVES[index[action]]


def test_the_groups_views():
    assert action_map((True, False, False)) == [DOWN, UP, LEFT, RIGHT, IDLE]  # up-down mirror
    assert action_map((False, False, True)) == [LEFT, RIGHT, UP, DOWN, IDLE]  # transpose
    assert len(set(GROUPS["flips"])) == 4 and len(set(VIEWS)) == 8
    assert all(not transpose for _, _, transpose in GROUPS["flips"])  # rows stay rows


def _network() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Flatten(), nn.Linear(4 * 7 * 7, 32), nn.Tanh(), nn.Linear(32, 5))


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_the_averaged_scores_turn_with_the_observation_for_any_network(group):
    sym = SymmetricScores(_network(), group)
    obs = torch.rand(6, 4, 7, 7)
    out = sym(obs)
    for view in GROUPS[group]:
        turned = sym(view_grid(obs, view))
        torch.testing.assert_close(turned[:, action_map(view)], out)
    plain = _network()(obs)
    assert not torch.allclose(out, plain)  # the views do differ for a network that learnt no symmetry


class TowardsTheMark(nn.Module):
    """Scores each move by the value of channel 1 on the cell it leads to: a rule that turns with the grid."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = obs.shape[-1] // 2
        return torch.stack([obs[:, 1, h + dr, h + dc] for dr, dc in MOVES], 1)


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_a_network_that_turns_with_the_grid_scores_the_same(group):
    obs = torch.rand(5, 2, 7, 7)
    torch.testing.assert_close(SymmetricScores(TowardsTheMark(), group)(obs), TowardsTheMark()(obs))


def test_an_unknown_group_is_refused():
    with pytest.raises(ValueError, match="group must be one of.*got 'rot45'"):
        SymmetricScores(_network(), "rot45")


TINY = ("map=random", "map.height=16", "map.width=16", "env.max_steps=100")
TINY += ("eval.episodes=4", "eval.num_envs=4", "eval.pool_size=4")


def test_eval_scores_a_shipped_model_with_the_views_and_labels_it(tmp_path):
    overrides = ["policy=ppo", "checkpoint=hybrid", *TINY]
    plain = evaluate(compose_eval(*overrides), tmp_path / "plain", overrides=overrides, echo=False)
    overrides.append("eval.symmetry=dihedral")
    both = evaluate(compose_eval(*overrides), tmp_path / "sym", overrides=overrides, echo=False)
    assert both["episodes"] == plain["episodes"] == 4
    assert both["config"]["eval"]["symmetry"] == "dihedral" and plain["config"]["eval"]["symmetry"] is None
    assert label_of(both) == "ppo (hybrid, dihedral)" and label_of(plain) == "ppo (hybrid)"
    policy, _ = load_learned_policy(str(pretrained_path("hybrid")), "ppo", "cpu", symmetry="flips")
    assert isinstance(policy.module.module.net, SymmetricScores)  # the greedy argmax reads the average
    sampled = [*overrides, "eval.actions=sample"]
    drawn = evaluate(compose_eval(*sampled), tmp_path / "sampled", overrides=sampled, echo=False)
    assert drawn["episodes"] == 4 and label_of(drawn) == "ppo (hybrid, sampled, dihedral)"
    actor, _ = load_learned_policy(str(pretrained_path("hybrid")), "ppo", "cpu", "sample", "dihedral")
    assert any(isinstance(m, SymmetricScores) for m in actor.module.modules())  # the logits are the average


def _recurrent_checkpoint(tmp_path) -> str:
    payload = load_checkpoint(pretrained_path("hybrid"))
    model = OmegaConf.to_container(compose_cfg("model=gru", "model.hidden=8", "model.memory=4").model)
    net = build_network(model, payload["obs_shape"], 5)
    config = {**payload["config"], "model": model}
    saved = build_payload(
        algo="ppo", learner_state={"model": net.state_dict()}, config=config, frames=0, batches=0,
        best_eval_success=None, run_state=None, obs_shape=payload["obs_shape"], device=torch.device("cpu"),
    )  # fmt: skip
    return str(save_checkpoint(tmp_path / "gru.pt", saved))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (
            ("policy=ppo", "checkpoint=hybrid", "eval.symmetry=rot45"),
            r"'eval\.symmetry' must be one of.*'rot45'",
        ),
        (
            ("policy=astar_replan", "eval.symmetry=flips"),
            r"'eval\.symmetry' is 'flips' but policy=astar_replan",
        ),
        (
            ("policy=ppo", "eval.symmetry=dihedral"),
            r"gru\.pt holds a recurrent model.*eval\.symmetry=dihedral",
        ),
    ],
    ids=["unknown-group", "classical-policy", "recurrent-model"],
)
def test_bad_symmetry_settings_are_refused_before_work(tmp_path, overrides, match):
    if "checkpoint=hybrid" not in overrides and "policy=ppo" in overrides:
        overrides = (*overrides, f"checkpoint={_recurrent_checkpoint(tmp_path)}")
    out = tmp_path / "out"
    with pytest.raises(ValueError, match=match):
        evaluate(compose_eval(*overrides, *TINY), out, overrides=[*overrides, *TINY], echo=False)
    assert not out.exists()
