"""Training config validation and the in-process pieces of the loop (no subprocess)."""

from __future__ import annotations

import os

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

from hybridnav.training import DivergedError, run_settings, train
from hybridnav.training.metrics import EpisodeTracker

CONF = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "conf"))
TINY = [
    "map.height=10",
    "map.width=10",
    "map.pool_size=8",
    "map.pool_reuse=4",
    "train.total_frames=512",
    "train.num_envs=16",
    "train.frames_per_batch=256",
    "algo.minibatch_size=128",
    "train.eval_episodes=4",
    "train.num_threads=1",
    "train.progress=lines",
]


def compose_cfg(*overrides: str):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose("config", overrides=list(overrides))


def test_defaults_validate_and_follow_the_paper():
    s = run_settings(compose_cfg())
    assert s.algo.name == "ppo" and s.model.name == "mlp" and s.logger.name == "tensorboard"
    assert s.train.total_frames == 5_000_000 and s.train.device == "cpu"
    paper = run_settings(compose_cfg("algo=ppo_paper")).algo
    assert (paper.optimizer, paper.lr) == ("rmsprop", 3e-5)
    dqn = run_settings(compose_cfg("algo=dqn")).algo
    assert (dqn.optimizer, dqn.lr, dqn.eps_start, dqn.eps_end, dqn.eps_frames) == (
        "rmsprop",
        3e-5,
        1.0,
        0.1,
        500_000,
    )
    assert dqn.double_dqn


@pytest.mark.parametrize(
    "override, key",
    [
        ("algo.name=a2c", "algo.name"),
        ("algo.optimizer=sgd", "algo.optimizer"),
        ("model.name=resnet", "model.name"),
        ("logger.name=wandb", "logger.name"),
        ("train.total_frames=100", "train.total_frames"),
        ("train.frames_per_batch=1000", "train.frames_per_batch"),
        ("algo.minibatch_size=3000", "algo.minibatch_size"),
        ("train.collector=ray", "train.collector"),
        ("train.device=tpu", "train.device"),
        ("algo.lr=-1", "algo.lr"),
        ("+train.epochs=3", "train.epochs"),
        ("+algo.eps_start=0.5", "algo.eps_start"),  # a DQN key under PPO is unknown
    ],
)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        run_settings(compose_cfg(override))


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_cuda_is_a_clear_error():
    with pytest.raises(ValueError, match="train.device.*CUDA is not available"):
        run_settings(compose_cfg("train.device=cuda"))


def test_bad_config_fails_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match="train.total_frames"):
        train(compose_cfg(*TINY, "train.total_frames=10"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_resume_from_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="gone.pt"):
        train(compose_cfg(*TINY, f"train.resume={tmp_path / 'gone.pt'}"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_nan_guard_stops_without_writing_a_bad_checkpoint(tmp_path):
    # rewards * 1e38 overflow float32: the value loss becomes inf on the first update
    with pytest.raises(DivergedError, match="diverged at frame 0.*no checkpoint"):
        train(compose_cfg(*TINY, "env=static", "algo.reward_scale=1e38"), tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoints" / "last.pt").exists()


def _batch(rewards, dones, successes):
    r = torch.tensor(rewards, dtype=torch.float32).unsqueeze(-1)
    d = torch.tensor(dones).unsqueeze(-1)
    s = torch.tensor(successes).unsqueeze(-1)
    n, t = r.shape[:2]
    nxt = {"reward": r, "done": d, "success": s, "collision": d & ~s}
    return TensorDict({"next": nxt}, [n, t])


def test_episode_tracker_sums_across_batch_boundaries():
    tr = EpisodeTracker()
    # env 0: an episode of 3 steps (1 + 2 + 3) spanning two batches, ending in success;
    # env 1: a 1-step collision, then a 2-step episode still running.
    first = tr.update(_batch([[1, 2], [-100, -1]], [[False, False], [True, False]], [[False] * 2] * 2))
    assert first["train/episodes"] == 1 and first["train/collision_rate"] == 1.0
    assert first["train/episode_reward"] == -100 and first["train/episode_length"] == 1
    second = tr.update(
        _batch([[3, 0], [-1, 0]], [[True, False], [False, False]], [[True, False], [False] * 2])
    )
    assert second["train/episodes"] == 1
    assert second["train/episode_reward"] == 6 and second["train/episode_length"] == 3
    assert second["train/success_rate"] == 1.0 and second["train/collision_rate"] == 0.0
    assert tr.recent_success == 0.5
    assert tr.update(_batch([[0], [0]], [[False], [False]], [[False], [False]])) == {}


def test_job_dirnames_are_readable_and_safe():
    from hybridnav.training.sweep import MAX_NAME, job_dirname

    assert job_dirname(0, "map.static_density=0.1,env.dynamic_density=0.02") == (
        "0_map.static_density=0.1,env.dynamic_density=0.02"
    )
    assert job_dirname(1, "map.path=data/movingai/den312d.map") == "1_map.path=data-movingai-den312d.map"
    a, b = job_dirname(2, "x=" + "1" * 300), job_dirname(2, "x=" + "1" * 299 + "2")
    assert len(a) == MAX_NAME and a != b and a.startswith("2_x=111")


def test_resume_needs_a_larger_budget(tmp_path):
    train(compose_cfg(*TINY, "train.total_frames=256"), tmp_path / "a")
    ckpt = tmp_path / "a" / "checkpoints" / "last.pt"
    with pytest.raises(ValueError, match="train.total_frames.*not above the 256 frames"):
        train(compose_cfg(*TINY, "train.total_frames=256", f"train.resume={ckpt}"), tmp_path / "b")
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_update_leaves_the_collected_batch_untouched(algo):
    from torchrl.collectors import Collector

    from hybridnav.env import make_env
    from hybridnav.models import action_spec
    from hybridnav.training.algorithms import build_algorithm

    extra = ["algo.learning_starts=0", "algo.batch_size=64"] if algo == "dqn" else ["algo.minibatch_size=128"]
    cfg = compose_cfg(*[o for o in TINY if not o.startswith("algo.")], f"algo={algo}", *extra)
    s = run_settings(cfg)
    algo_ = build_algorithm(s, [6, 15, 15], action_spec(), torch.device("cpu"))
    env = make_env(cfg, num_envs=16)
    collector = Collector(env, algo_.policy, frames_per_batch=256, total_frames=-1)
    batch = next(iter(collector))
    collector.shutdown()
    reward = batch.get(("next", "reward")).clone()
    keys = set(batch.keys(True, True))
    logs = algo_.update(batch)
    assert torch.equal(batch.get(("next", "reward")), reward)  # reward scaling is the loss's business
    assert set(batch.keys(True, True)) == keys  # no advantage / value keys leak into the caller's batch
    assert any(k.startswith("loss/") for k in logs)
