"""Training config validation and the in-process pieces of the loop (no subprocess)."""

from __future__ import annotations

import dataclasses
import importlib.util
import inspect
import os
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from tensordict import TensorDict

from hybridnav.cli import composition_error_message
from hybridnav.compose import VERSION_BASE
from hybridnav.config import (
    ALGO_SCHEMAS,
    ALGORITHMS,
    DQN_NAMES,
    LOGGERS,
    MODEL_SCHEMAS,
    PPO_NAMES,
    CNNSettings,
)
from hybridnav.training import DivergedError, run_settings, train
from hybridnav.training.episode_stats import EpisodeTracker

from conftest import TINY_RUN, compose_cfg, run_app

CONF = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "conf"))
ROOT = Path(CONF).parent
TINY = [*TINY_RUN, "train.total_frames=512", "algo.minibatch_size=128", "train.eval_episodes=4"]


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
        ("train.precision=fp16", "train.precision"),
        ("algo.lr=-1", "algo.lr"),
        ("+train.epochs=3", "train.epochs"),
        ("+algo.eps_start=0.5", "algo.eps_start"),  # a DQN key under PPO is unknown
    ],
)
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        run_settings(compose_cfg(override))


@pytest.mark.parametrize(
    "override, message",
    [
        ("train.num_envs=abc", "config key 'train.num_envs' must be an integer, got 'abc'"),
        ("algo.lr=fast", "config key 'algo.lr' must be a number, got 'fast'"),
        ("algo.eps_start=0.5", "unknown config key 'algo.eps_start' (known: ['name', 'optimizer', "),
        ("model.hidden=1.5", "config key 'model.hidden' must be an integer, got 1.5"),
        ("model.channels=[8]", "unknown config key 'model.channels' (known: ['name', 'hidden'])"),
        ("model.channels=[8,x]", "config key 'model.channels[1]' must be an integer, got 'x'"),
        ("train.epochs=3", "unknown config key 'train.epochs' (known: ['total_frames', "),
        ("imitation.rounds=some", "config key 'imitation.rounds' must be an integer, got 'some'"),
        ("train.resume=[1]", "config key 'train.resume' must be a string or null, got [1]"),
        ("logger.flush_secs=soon", "config key 'logger.flush_secs' must be an integer, got 'soon'"),
    ],
)
def test_hydra_rejects_wrong_types_and_unknown_keys_naming_the_full_key(override, message):
    overrides = ["model=cnn", override] if "channels" in override and "," in override else [override]
    with pytest.raises(ConfigCompositionException) as info:
        compose_cfg(*overrides)
    assert composition_error_message(info.value).startswith(message)


def test_every_group_option_composes_and_validates():
    from omegaconf import OmegaConf

    for group, table in (("algo", ALGO_SCHEMAS), ("model", MODEL_SCHEMAS), ("logger", LOGGERS)):
        for path in (ROOT / "conf" / group).glob("*.yaml"):  # each option extends its schema
            schema = table[ALGORITHMS[path.stem].family] if group == "algo" else table[path.stem]
            assert OmegaConf.get_type(compose_cfg(f"{group}={path.stem}")[group]) is schema, path
    for name, spec in ALGORITHMS.items():
        algo = run_settings(compose_cfg(f"algo={name}")).algo
        assert algo.name == name and type(algo) is spec.settings
    assert run_settings(compose_cfg("model=cnn")).model == CNNSettings("cnn", 128, [16, 32], [2, 1])
    assert run_settings(compose_cfg("logger=csv")).logger.name == "csv"
    for group, option in [("env", "static"), ("guidance", "off"), ("guidance", "on"), ("map", "random")]:
        run_settings(compose_cfg(f"{group}={option}"))
    s = run_settings(compose_cfg("env=static", "guidance=off"))
    assert s.world.env.dynamic_density == 0.0 and not s.world.guidance.observe


def test_one_table_of_names_per_group():
    """The option files of conf/, the schemas and the name tables agree."""
    from hybridnav.models import MODELS

    def options(group: str) -> set[str]:
        return {p.stem for p in (ROOT / "conf" / group).glob("*.yaml")}

    assert options("algo") == set(ALGORITHMS) and PPO_NAMES == ("ppo", "ppo_paper") and DQN_NAMES == ("dqn",)
    assert {spec.family for spec in ALGORITHMS.values()} == set(ALGO_SCHEMAS)
    assert options("logger") == set(LOGGERS)
    assert options("model") == set(MODEL_SCHEMAS) == set(MODELS)
    for name, schema in MODEL_SCHEMAS.items():  # a model schema lists exactly what its network is built from
        built_from = list(inspect.signature(MODELS[name]).parameters)[2:]  # after obs_shape, out_features
        keys = {f.name for f in dataclasses.fields(schema)} - {"name"}
        assert set(built_from) == keys


def test_the_slurm_launcher_config_composes():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    with initialize_config_dir(config_dir=CONF, version_base=VERSION_BASE):
        overrides = ["hydra/launcher=slurm", "hydra.launcher.partition=cpu"]
        launcher = compose("config", overrides=overrides, return_hydra_config=True).hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert launcher.signal_delay_s == 120 and launcher.timeout_min == 60
    assert launcher.partition == "cpu" and launcher.cpus_per_task == 2


def test_imitation_uses_the_schema_settings():
    """One ImitationSettings: the warm start takes the schema's class (no copy to keep in step)."""
    from hybridnav import config
    from hybridnav.training import imitation

    assert imitation.ImitationSettings is config.ImitationSettings


@pytest.mark.parametrize(
    "args, line",
    [
        (["fov.size=abc"], "error: config key 'fov.size' must be an integer, got 'abc'"),
        (["algo=sac"], "error: unknown option algo=sac (config group 'algo' has: dqn, ppo, ppo_paper)"),
        (
            ["logger=wandb"],
            "error: config key 'logger.name' is 'wandb' but the wandb package is not installed",
        ),
    ],
    ids=["wrong-type", "unknown-option", "wandb-missing"],
)
def test_cli_bad_config_is_one_line_and_exit_2(tmp_path, args, line):
    if "logger=wandb" in args and importlib.util.find_spec("wandb") is not None:
        pytest.skip("wandb is installed")
    proc = run_app("train.py", *args, f"hydra.run.dir={tmp_path / 'run'}")
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert (
        lines[-1].startswith(line)
        and "Traceback" not in proc.stderr
        and "HYDRA_FULL_ERROR" not in proc.stderr
    )
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_cli_full_error_shows_hydras_trace(tmp_path):
    """With HYDRA_FULL_ERROR=1 the composition error itself propagates (the real command prints its
    traceback and exits 1)."""
    with pytest.raises(ConfigCompositionException, match="fov.size"):
        run_app("train.py", "fov.size=abc", f"hydra.run.dir={tmp_path}", env={"HYDRA_FULL_ERROR": "1"})


def test_cli_help_lists_the_config_groups():
    app = run_app("train.py", "--help")
    assert app.returncode == 0
    assert "train is powered by Hydra" in app.stdout and "algo: dqn, ppo, ppo_paper" in app.stdout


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


def test_resume_needs_a_larger_budget(tmp_path, tiny_run):
    ckpt = tiny_run / "checkpoints" / "last.pt"  # 768 frames
    with pytest.raises(ValueError, match="train.total_frames.*not above the 768 frames"):
        train(compose_cfg(*TINY, "train.total_frames=768", f"train.resume={ckpt}"), tmp_path / "b")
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


def test_ppo_and_dqn_implement_the_algorithm_protocol():
    """The trainer calls only what :class:`Algorithm` declares, and both learners declare it alike."""
    from hybridnav.models import action_spec
    from hybridnav.training.algorithms import Algorithm, build_algorithm

    members = [m for m in vars(Algorithm) if not m.startswith("_")]
    assert {"update", "on_batch", "set_progress", "greedy", "state_dict", "load_state_dict"} <= set(members)
    for name in ("ppo", "dqn"):
        settings = run_settings(
            compose_cfg(
                *TINY_RUN,
                f"algo={name}",
                "algo.minibatch_size=128" if name == "ppo" else "algo.batch_size=32",
            )
        )
        algo = build_algorithm(settings, [6, 15, 15], action_spec(), torch.device("cpu"))
        assert isinstance(algo, Algorithm)
        for member in members:
            declared = getattr(Algorithm, member)
            if callable(declared):
                want = list(inspect.signature(declared).parameters)
                assert list(inspect.signature(getattr(type(algo), member)).parameters) == want, (name, member)


def test_the_imitation_observation_check_runs_before_any_work(tmp_path):
    """fov.moving_value must be storable as int8 halves for train.imitation: rejected by run_settings,
    before train() writes anything."""
    run = [*TINY_RUN, "algo.minibatch_size=128", "train.imitation=fov_replan", "train.total_frames=256"]
    bad = [*run, "fov.moving_value=0.3"]
    with pytest.raises(ValueError, match=r"'fov\.moving_value' must be a multiple of 1/2 .*0\.3"):
        run_settings(compose_cfg(*bad))
    with pytest.raises(ValueError, match=r"fov\.moving_value"):
        train(compose_cfg(*bad), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    run_settings(compose_cfg(*run, "fov.moving_value=2.0"))
