"""PPO must actually learn: on a small fixed static map it reaches >= 90% greedy success.

Fails when learning is broken (wrong advantages, a sign error in the loss, an optimizer that never
steps, actions decoupled from observations, ...). 24 batches of 2048 frames at a constant learning rate of
1e-3, in float32 and in bf16 (whose products are emulated, slowly, on CPUs without bfloat16 instructions).
"""

from __future__ import annotations

import os

import pytest
import torch
from hydra import compose, initialize_config_dir

from hybridnav.models import MLP
from hybridnav.models.actors import greedy_policy
from hybridnav.rollout.runner import EvaluationSet
from hybridnav.training import load_policy, run_settings, train

CONF = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "conf"))

# 10x10, '@' blocked: walls force detours, so following the observed guidance has to be learnt.
TINY_MAP = """\
type octile
height 10
width 10
map
..........
..@@@.....
......@...
.@....@...
.@....@@..
.@........
...@@.....
.......@..
..@....@..
..........
"""


@pytest.mark.parametrize("precision", ["fp32", "bf16"])  # bf16 must learn as well to be worth offering
def test_ppo_learns_to_reach_the_goal_on_a_small_static_map(tmp_path, precision):
    frames = 24 * 2048
    map_file = tmp_path / "tiny.map"
    map_file.write_text(TINY_MAP)
    overrides = [
        "env=static",
        "map=movingai",
        f"map.path={map_file}",
        "map.pool_size=64",
        f"train.total_frames={frames}",
        "train.num_envs=64",
        "train.frames_per_batch=2048",
        "algo.minibatch_size=512",
        "algo.lr=1e-3",
        "algo.anneal_lr=false",
        "train.eval_every=0",
        "train.eval_episodes=64",
        "train.eval_image=false",
        "train.num_threads=1",
        "train.progress=lines",
        f"train.precision={precision}",
    ]
    with initialize_config_dir(config_dir=CONF, version_base=None):
        cfg = compose("config", overrides=overrides)
    settings = run_settings(cfg)

    # The task is not trivial: an untrained greedy policy rarely reaches the goal.
    torch.manual_seed(0)
    other = EvaluationSet(settings.world, 64, seed=12345)
    untrained = other.run(greedy_policy(MLP((6, 15, 15), 5, hidden=128))).metrics()
    assert untrained["success_rate"] < 0.5

    result = train(cfg, tmp_path / "run")
    assert result.frames == frames
    assert result.last_eval_success >= 0.9, f"greedy success {result.last_eval_success:.1%} after training"

    # The saved policy generalises to start/goal pairs it never saw (another seed's worlds).
    policy, _ = load_policy(tmp_path / "run" / "checkpoints" / "last.pt")
    assert other.run(policy).metrics()["success_rate"] >= 0.9
