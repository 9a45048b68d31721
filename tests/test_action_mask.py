"""``env.action_mask``: the env's ``"action_mask"`` output and the masked actors that read it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from hybridnav.checkpoint import load_policy
from hybridnav.config import world_settings
from hybridnav.env import make_env
from hybridnav.env.grid_env import DOWN, IDLE, LEFT, MOVES, RIGHT, UP
from hybridnav.evaluation.evaluate import evaluate
from hybridnav.maps import parse_ascii_map
from hybridnav.models import action_spec, greedy_policy, ppo_actor, q_actor
from hybridnav.training import train
from hybridnav.training.algorithms import build_algorithm
from hybridnav.training.config import run_settings
from hybridnav.worlds import Worlds, make_world

from conftest import compose_cfg, compose_eval, settings

MASKS = ("none", "static", "shield")
# Crowded small worlds: many masked moves, many obstacles next to the robot.
CROWDED = ("map.height=16", "map.width=16", "map.static_density=0.25", "env.dynamic_density=0.08")


@pytest.mark.parametrize("mask", MASKS)
@pytest.mark.parametrize("num_envs", [1, 16])
def test_check_env_specs_with_each_mask(mask, num_envs):
    env = make_env(compose_cfg("map.pool_size=16", f"env.action_mask={mask}"), num_envs=num_envs)
    check_env_specs(env, seed=0)
    td = env.reset()
    if mask == "none":  # the paper: no mask anywhere
        assert "action_mask" not in env.observation_spec.keys() and "action_mask" not in td.keys()
    else:
        spec = env.observation_spec["action_mask"]
        assert spec.shape == (num_envs, 5) and spec.dtype == torch.bool
        assert td["action_mask"].shape == (num_envs, 5) and td["action_mask"].dtype == torch.bool
        out = env.rand_step(td)["next"]
        assert out["action_mask"].shape == (num_envs, 5)


def test_bad_action_mask_is_rejected_naming_key_and_value():
    with pytest.raises(ValueError, match=r"env\.action_mask.*'bogus'"):
        world_settings(compose_cfg("env.action_mask=bogus"))


def test_the_mask_never_changes_the_dynamics():
    """Same seed, same actions (masked ones included): same observations, rewards and ends for every
    mask; only the extra key differs. So ``none`` is the paper and a masked action still executes."""
    runs = {}
    for mask in MASKS:
        env = make_env(compose_cfg("map.pool_size=8", *CROWDED, f"env.action_mask={mask}"), num_envs=8)
        gen = torch.Generator().manual_seed(1)
        td = env.reset()
        trace = []
        for _ in range(60):
            td["action"] = torch.randint(0, 5, (8,), generator=gen)
            out, td = env.step_and_maybe_reset(td)
            nxt = out["next"]
            trace.append(torch.cat([nxt["observation"].flatten(1), nxt["reward"], nxt["done"].float()], 1))
        runs[mask] = torch.stack(trace)
    assert torch.equal(runs["none"], runs["static"]) and torch.equal(runs["none"], runs["shield"])


def one_world(text: str, routes=()) -> Worlds:
    blocked, marks = parse_ascii_map(text)
    return make_world(blocked, marks["S"], marks["G"], routes=list(routes))


def masks_at_reset(worlds: Worlds, *overrides: str) -> torch.Tensor:
    env = make_env(settings(*overrides), num_envs=len(worlds), worlds=worlds)
    return env.reset()["action_mask"]


def allowed(*actions: int) -> list[bool]:
    return [a in actions for a in range(5)]


def test_static_mask_masks_exactly_the_walls_and_the_map_edge():
    corner = one_world(
        """
        S#..
        ..#.
        ...G
        """
    )
    walled = one_world(
        """
        .#..
        .S#.
        ...G
        """
    )
    open_cell = one_world(
        """
        ....
        .S..
        ...G
        """
    )
    mask = masks_at_reset(Worlds.cat(Worlds.cat(corner, walled), open_cell), "env.action_mask=static")
    assert mask[0].tolist() == allowed(DOWN, IDLE)  # up / left off the map, right a wall
    assert mask[1].tolist() == allowed(DOWN, LEFT, IDLE)  # up and right walls
    assert mask[2].tolist() == allowed(UP, DOWN, LEFT, RIGHT, IDLE)


OPEN = """
.......
.......
.......
...S...
.......
.......
......G
"""  # robot at (3, 3)


@pytest.mark.parametrize(
    "route, shielded",
    [
        ([(3, 4), (3, 5)], allowed(UP, DOWN, LEFT, IDLE)),  # beside the robot: only its own cell masked
        ([(2, 4), (2, 5)], allowed(DOWN, LEFT, IDLE)),  # diagonal: it could step up-left or down-right
        ([(3, 5), (3, 6)], allowed(UP, DOWN, LEFT, IDLE)),  # two cells right: it could step next to us
        ([(1, 3), (0, 3)], allowed(DOWN, LEFT, RIGHT, IDLE)),  # two cells up
        ([(0, 0), (0, 1)], allowed(UP, DOWN, LEFT, RIGHT, IDLE)),  # far: nothing to fear this step
    ],
)
def test_shield_masks_cells_on_and_next_to_a_visible_obstacle_never_idle(route, shielded):
    world = one_world(OPEN, routes=[route])
    assert masks_at_reset(world, "env.action_mask=shield", "fov.size=5").tolist() == [shielded]
    assert masks_at_reset(world, "env.action_mask=static", "fov.size=5").tolist() == [allowed(*range(5))]


def test_shield_ignores_obstacles_outside_the_field_of_view():
    world = one_world(OPEN, routes=[[(3, 5), (3, 6)]])  # two cells right of the robot
    assert masks_at_reset(world, "env.action_mask=shield", "fov.size=5").tolist() == [allowed(0, 1, 2, 4)]
    # a 3 x 3 view does not see it, so the robot cannot know
    assert masks_at_reset(world, "env.action_mask=shield", "fov.size=3").tolist() == [allowed(*range(5))]


def test_shield_never_masks_idle_even_when_surrounded():
    world = one_world(
        """
        ..#..
        .....
        #.S.#
        .....
        ..#.G
        """,
        routes=[[(1, 2), (1, 1)], [(2, 1), (3, 1)], [(3, 2), (3, 3)], [(2, 3), (1, 3)]],
    )
    assert masks_at_reset(world, "env.action_mask=shield").tolist() == [allowed(IDLE)]


def brute_force_mask(env, mode: str) -> torch.Tensor:
    """The mask rule written out cell by cell, from the env's state."""
    n, width, half = env.num_envs, env.width, env.half
    out = torch.ones(n, 5, dtype=torch.bool)
    for i in range(n):
        blocked = env.worlds.blocked[int(env.world_id[i])]
        r, c = (int(v) for v in env.pos[i])
        obstacles = [divmod(int(cell), width) for cell in env.obstacles.cell[i]]
        seen = [(orow, ocol) for orow, ocol in obstacles if abs(orow - r) <= half and abs(ocol - c) <= half]
        for a, (dr, dc) in enumerate(MOVES[:4]):
            tr, tc = r + dr, c + dc
            if not (0 <= tr < env.height and 0 <= tc < width) or bool(blocked[tr, tc]):
                out[i, a] = False
            elif mode == "shield" and any(abs(orow - tr) + abs(ocol - tc) <= 1 for orow, ocol in seen):
                out[i, a] = False
    return out


@pytest.mark.parametrize("mode", ["static", "shield"])
@pytest.mark.parametrize("fov", [5, 15])
def test_mask_matches_the_rule_cell_by_cell_over_a_rollout(mode, fov):
    env = make_env(
        compose_cfg("map.pool_size=8", *CROWDED, f"env.action_mask={mode}", f"fov.size={fov}"), num_envs=6
    )
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    masked = 0
    for _ in range(40):
        assert torch.equal(td["action_mask"], brute_force_mask(env, mode))
        masked += int((~td["action_mask"]).sum())
        td["action"] = torch.multinomial(td["action_mask"].float(), 1, generator=gen).squeeze(1)
        _, td = env.step_and_maybe_reset(td)
    assert masked > 0


def random_unmasked_rollout(mode: str, steps: int, fov: int = 15) -> tuple[int, int]:
    """(collisions, goals) of a policy drawing uniformly among the allowed actions."""
    overrides = (
        "map.pool_size=64",
        *CROWDED,
        f"env.action_mask={mode}",
        f"fov.size={fov}",
        "map.pool_reuse=4",
    )
    env = make_env(compose_cfg(*overrides), num_envs=32)
    gen = torch.Generator().manual_seed(3)
    td = env.reset()
    collisions = goals = 0
    for _ in range(steps):
        td["action"] = torch.multinomial(td["action_mask"].float(), 1, generator=gen).squeeze(1)
        out, td = env.step_and_maybe_reset(td)
        collisions += int(out["next", "collision"].sum())
        goals += int(out["next", "success"].sum())
    return collisions, goals


@pytest.mark.parametrize("fov", [5, 15])
def test_shield_never_lets_the_robot_collide(fov):
    # 32 envs x 1500 steps among 20 obstacles on 16 x 16 maps, many episodes
    collisions, goals = random_unmasked_rollout("shield", 1500, fov)
    assert collisions == 0
    assert goals > 0  # episodes did end and restart on new worlds


def test_static_mask_alone_still_collides_with_moving_obstacles():
    # the same random walker with only the static mask: only moving obstacles are left to hit
    collisions, _ = random_unmasked_rollout("static", 300)
    assert collisions > 0


def tiny_run(*overrides: str):
    return run_settings(compose_cfg("map.pool_size=16", *CROWDED, "train.num_envs=16", *overrides))


def test_ppo_actor_never_samples_a_masked_action():
    s = tiny_run("env.action_mask=shield", "train.frames_per_batch=256", "algo.minibatch_size=128")
    algo = build_algorithm(s, (6, 15, 15), action_spec(), torch.device("cpu"))
    with torch.no_grad():  # the unmasked actor would almost always go up
        algo.actor_net.out.bias.copy_(torch.tensor([10.0, 0.0, 0.0, 0.0, 0.0]))
    env = make_env(s.world, num_envs=16)
    collector = Collector(
        env, algo.policy, frames_per_batch=256, total_frames=256 * 8, auto_register_policy_transforms=False
    )
    up_masked = up_allowed = up_taken = 0
    for batch in collector:
        mask, action = batch["action_mask"], batch["action"]  # (16, T, 5), (16, T)
        assert bool(mask.gather(-1, action.unsqueeze(-1)).all()), "a masked action was sampled"
        assert torch.isfinite(batch["action_log_prob"]).all()
        up_masked += int((~mask[..., UP]).sum())
        up_allowed += int(mask[..., UP].sum())
        up_taken += int((action == UP).sum())
        logs = algo.update(batch)  # the loss rebuilds the MaskedCategorical from the minibatch's mask
        assert all(v == v for v in logs.values())  # finite / not NaN
    collector.shutdown()
    assert up_masked > 100  # up was masked often ...
    assert up_taken > 0.9 * up_allowed  # ... and taken wherever it was allowed


def test_ppo_minibatches_carry_the_mask():
    s = tiny_run("env.action_mask=static", "train.frames_per_batch=256", "algo.minibatch_size=128")
    algo = build_algorithm(s, (6, 15, 15), action_spec(), torch.device("cpu"))
    env = make_env(s.world, num_envs=16)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch = env.rollout(16, algo.policy, break_when_any_done=False)
    algo.update(batch)
    assert "action_mask" in algo.buffer.sample().keys()


def test_dqn_explores_and_acts_greedily_among_allowed_actions_only():
    s = tiny_run(
        "algo=dqn", "env.action_mask=shield", "algo.batch_size=32", "algo.learning_starts=64",
        "algo.buffer_size=1024", "algo.updates_per_batch=2",
    )  # fmt: skip
    algo = build_algorithm(s, (6, 15, 15), action_spec(), torch.device("cpu"))
    with torch.no_grad():
        algo.q_net.out.bias.copy_(torch.tensor([10.0, 0.0, 0.0, 0.0, 0.0]))
    env = make_env(s.world, num_envs=16)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        explore = env.rollout(32, algo.policy, break_when_any_done=False)  # epsilon = 1: uniform draws
        algo.egreedy.eps.fill_(0.0)
        exploit = env.rollout(32, algo.policy, break_when_any_done=False)  # epsilon = 0: masked argmax
    for batch in (explore, exploit):
        assert bool(batch["action_mask"].gather(-1, batch["action"].unsqueeze(-1)).all())
    assert set(explore["action"].unique().tolist()) == set(range(5))  # exploration did draw everything
    up_ok = exploit["action_mask"][..., UP]
    assert bool((exploit["action"][up_ok] == UP).all()) and bool((~up_ok).any())
    logs = algo.update(explore)  # TD targets over allowed next actions (masks stored in the buffer)
    assert "loss/td" in logs and logs["loss/td"] == logs["loss/td"]
    assert "action_mask" in algo.buffer.sample().keys(include_nested=True)


class FixedScores(nn.Module):
    """Ignores the observation and returns the given scores (B, 5)."""

    def __init__(self, scores: torch.Tensor):
        super().__init__()
        self.scores = scores

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.scores


def test_masked_argmax_picks_the_best_allowed_score():
    gen = torch.Generator().manual_seed(0)
    scores = torch.randn(256, 5, generator=gen)
    mask = torch.rand(256, 5, generator=gen) < 0.5
    mask[:, IDLE] = True
    expected = scores.masked_fill(~mask, float("-inf")).argmax(-1)
    assert not torch.equal(expected, scores.argmax(-1))  # the mask does change the choice
    td = TensorDict({"observation": torch.zeros(256, 6, 15, 15), "action_mask": mask}, batch_size=[256])
    net = FixedScores(scores)
    assert torch.equal(greedy_policy(net, action_mask=True)(td.clone())["action"], expected)
    q = q_actor(net, action_spec(), action_mask=True)(td.clone())
    assert torch.equal(q["action"], expected)
    assert torch.allclose(q["chosen_action_value"].squeeze(-1), scores.gather(1, expected[:, None])[:, 0])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(ppo_actor(net, action_spec(), action_mask=True)(td.clone())["action"], expected)
    assert torch.equal(greedy_policy(net)(td.clone())["action"], scores.argmax(-1))  # unmasked: as before


TRAIN_TINY = (
    "map.height=10", "map.width=10", "map.pool_size=8", "train.total_frames=256", "train.num_envs=16",
    "train.frames_per_batch=256", "train.eval_every=0", "train.eval_episodes=4", "train.checkpoint_every=0",
    "train.num_threads=1", "train.progress=lines", "train.eval_image=false", "algo.minibatch_size=128",
)  # fmt: skip


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> dict[str, Path]:
    """Tiny PPO checkpoints trained in process with and without the shield."""
    out = {}
    for mask in ("none", "shield"):
        run = tmp_path_factory.mktemp(f"train_{mask}")
        result = train(compose_cfg(*TRAIN_TINY, f"env.action_mask={mask}"), run)
        out[mask] = result.checkpoint
    return out


def test_a_masked_checkpoint_loads_a_masked_greedy_policy(checkpoints):
    policy, config = load_policy(checkpoints["shield"])
    assert config["env"]["action_mask"] == "shield"
    assert "action_mask" in policy.in_keys
    mask = torch.zeros(8, 5, dtype=torch.bool)
    mask[:, IDLE] = True
    td = TensorDict({"observation": torch.rand(8, 6, 15, 15), "action_mask": mask}, batch_size=[8])
    assert bool((policy(td)["action"] == IDLE).all())  # idle is all that is allowed
    plain, _ = load_policy(checkpoints["none"])
    assert "action_mask" not in plain.in_keys


@pytest.mark.parametrize(
    "trained, overrides, evaluated",
    [
        ("shield", ["env.action_mask=none"], "none"),
        ("shield", ["env=static"], "none"),  # a whole env group from the command line brings its default
        ("none", ["env.action_mask=shield"], "shield"),
    ],
)
def test_eval_rejects_a_checkpoint_whose_mask_differs(checkpoints, tmp_path, trained, overrides, evaluated):
    args = ["policy=ppo", f"checkpoint={checkpoints[trained]}", "eval.episodes=2", *overrides]
    match = (
        rf"config key 'env\.action_mask' is '{evaluated}' but .* trained with env\.action_mask='{trained}'"
    )
    with pytest.raises(ValueError, match=match):
        evaluate(compose_eval(*args), tmp_path / "out", overrides=args, echo=False)
    assert not (tmp_path / "out").exists()  # rejected before any episode


@pytest.mark.parametrize("mask", ["none", "shield"])
def test_eval_runs_a_checkpoint_with_its_own_mask(checkpoints, tmp_path, mask):
    args = ["policy=ppo", f"checkpoint={checkpoints[mask]}", "eval.episodes=4"]
    result = evaluate(compose_eval(*args), tmp_path / "out", overrides=args, echo=False)
    assert result["config"]["env"]["action_mask"] == mask  # the stored env config, mask included
    if mask == "shield":
        assert result["collision_rate"] == 0.0  # the shielded greedy policy never collides (S = 15)
