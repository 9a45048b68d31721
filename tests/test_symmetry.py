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
from hybridnav.training.config import run_settings
from hybridnav.training.imitation import _fit, _turned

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


# ---------------------------------------------------------------- imitation.symmetry: the fit's views
def _marks(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """States (int8, half units) with one mark on the up or the left neighbour only, and its move."""
    g = torch.Generator().manual_seed(3)
    obs = torch.randint(0, 2, (n, 2, 5, 5), generator=g, dtype=torch.int8)  # noise in channel 0
    obs[:, 1] = 0
    labels = torch.where(torch.rand(n, generator=g) < 0.5, UP, LEFT)
    for action in (UP, LEFT):
        dr, dc = MOVES[action]
        obs[labels == action, 1, 2 + dr, 2 + dc] = 2
    return obs, labels


def _accuracy_in_every_view(group: str | None) -> list[float]:
    torch.manual_seed(0)
    net = nn.Sequential(nn.Flatten(), nn.Linear(50, 64), nn.ReLU(), nn.Linear(64, 5))
    obs, labels = _marks(2048)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    _fit(net, opt, obs, labels, None, 8, 256, torch.Generator().manual_seed(0), views=group)
    x = obs.float() / 2
    with torch.no_grad():
        return [float((net(view_grid(x, v)).argmax(1) == index_of(v)[labels]).float().mean()) for v in VIEWS]


def index_of(view) -> torch.Tensor:
    return torch.tensor(action_map(view))


def test_the_fit_in_random_views_learns_the_moves_the_data_never_shows():
    plain = _accuracy_in_every_view(None)
    turned = _accuracy_in_every_view("dihedral")
    assert plain[0] > 0.95 and min(plain) < 0.5  # seen only up and left, it cannot go down or right
    assert min(turned) > 0.95  # each minibatch in a random view: every direction, labels turned alike


def test_the_fit_turns_the_masks_and_the_action_sets_with_the_observation():
    obs, labels = _marks(64)
    x = obs.float() / 2
    sets = torch.zeros(64, 5, dtype=torch.bool).scatter_(1, labels.unsqueeze(1), True)
    mask = sets | (torch.arange(5) == IDLE)
    g = torch.Generator().manual_seed(1)
    for _ in range(16):
        state = g.get_state()
        turned, turned_mask, turned_labels = _turned("dihedral", x, mask, labels, g)
        g.set_state(state)
        _, _, turned_sets = _turned("dihedral", x, None, sets, g)
        marked = turned[:, 1].flatten(1).argmax(1)  # the mark's cell in the turned view
        dr, dc = marked // 5 - 2, marked % 5 - 2
        assert all(MOVES[int(a)] == (int(r), int(c)) for a, r, c in zip(turned_labels, dr, dc, strict=True))
        assert torch.equal(turned_sets, turned_mask & ~(torch.arange(5) == IDLE))
        assert torch.equal(turned_sets.float().argmax(1), turned_labels)


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["imitation.symmetry=rot45"], r"'imitation\.symmetry' must be one of.*'rot45'"),
        (
            ["model=gru", "imitation.symmetry=flips"],
            r"'imitation\.symmetry' must be None with model\.name='gru'",
        ),
    ],
    ids=["unknown-group", "recurrent"],
)
def test_bad_imitation_views_are_refused(overrides, match):
    with pytest.raises(ValueError, match=match):
        run_settings(compose_cfg("train.imitation=fov_replan", *overrides))
