"""The models in models/ load safely, by file or by name, run in eval.py's path from a fresh clone, and the
paper-faithful ones say so in their stored config."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict

import hybridnav
from hybridnav.config import flatten
from hybridnav.evaluation import evaluate
from hybridnav.resources import is_pretrained_name
from hybridnav.training import load_policy

from conftest import CONF, ROOT

MODELS = ROOT / "models"
PAPER_FAITHFUL = {"static.pt": "static", "no_guidance.pt": "dynamic", "hybrid_paper.pt": "dynamic"}
ALL = sorted(p.name for p in MODELS.glob("*.pt"))


def test_the_paper_and_hybrid_models_are_shipped():
    assert {"static.pt", "no_guidance.pt", "hybrid_paper.pt", "hybrid.pt", "hybrid_shielded.pt"} <= set(ALL)
    for name in ALL:
        assert (MODELS / name).stat().st_size < 4_000_000, name  # a few MB at most


@pytest.mark.parametrize("name", sorted(PAPER_FAITHFUL))
def test_paper_faithful_models_store_the_paper_setup(name):
    payload = torch.load(MODELS / name, weights_only=True)
    c = payload["config"]
    assert payload["algo"] == "ppo" and payload["frames"] <= 5_000_000
    assert c["model"] == {"name": "mlp", "hidden": 128}
    assert c["train"]["imitation"] is None
    assert c["env"]["action_mask"] == "none" and c["env"]["name"] == PAPER_FAITHFUL[name]
    assert c["guidance"]["replan"] is False
    assert c["fov"]["size"] == 15 and c["fov"]["stack"] == 3
    assert c["reward"] == {"r1": -1.0, "r2": 10.0, "r3": 4.0, "r_collision": -100.0, "r_terminal": 100.0}
    assert payload["obs_shape"] == [6, 15, 15]
    assert c["guidance"]["observe"] is (name != "no_guidance.pt")


def test_the_shielded_models_say_so_in_their_name():
    for name in ALL:
        mask = torch.load(MODELS / name, weights_only=True)["config"]["env"]["action_mask"]
        assert (mask == "shield") is name.endswith("_shielded.pt"), name


@pytest.mark.parametrize("name", ALL)
def test_shipped_model_runs_in_eval(name, tmp_path):
    policy, config = load_policy(MODELS / name)
    # at most 300 steps an episode: a timed-out episode on a map=mix canvas would run 64 x 64 steps
    overrides = [
        "policy=ppo",
        f"checkpoint={MODELS / name}",
        "eval.episodes=4",
        "eval.num_envs=4",
        "env.max_steps=300",
    ]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("eval", overrides=[*overrides, "eval.progress=false", "eval.pool_size=4"])
    result = evaluate(cfg, tmp_path, overrides=overrides, echo=False)
    assert result["episodes"] == 4 and Path(tmp_path / "eval.json").is_file()
    assert result["config"]["env"]["action_mask"] == config["env"]["action_mask"]  # the stored env is used


def test_pretrained_names_are_the_shipped_files():
    assert hybridnav.pretrained_names() == [Path(name).stem for name in ALL]


def test_load_pretrained_by_name_is_the_files_policy():
    policy, config = hybridnav.load_pretrained("hybrid")
    ref, ref_config = load_policy(MODELS / "hybrid.pt")
    assert config == ref_config
    obs = torch.rand(8, *torch.load(MODELS / "hybrid.pt", weights_only=True)["obs_shape"])
    mask = torch.rand(8, 5) < 0.7
    mask[:, 4] = True  # idle is always allowed
    td = TensorDict({"observation": obs, "action_mask": mask}, batch_size=[8])
    torch.testing.assert_close(policy(td.clone())["action"], ref(td.clone())["action"])


def test_unknown_pretrained_name_lists_the_available_ones():
    with pytest.raises(ValueError, match="unknown pretrained model 'hybird'; available: .*hybrid, "):
        hybridnav.load_pretrained("hybird")


def test_eval_takes_a_shipped_model_by_name(tmp_path):
    overrides = ["policy=ppo", "checkpoint=hybrid_shielded", "eval.episodes=2", "eval.num_envs=2"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("eval", overrides=[*overrides, "eval.progress=false", "eval.pool_size=2"])
    result = evaluate(cfg, tmp_path, overrides=overrides, echo=False)
    assert Path(result["checkpoint"]) == MODELS / "hybrid_shielded.pt"
    assert result["config"]["env"]["action_mask"] == "shield"  # the named model's stored env is used
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("eval", overrides=["policy=ppo", "checkpoint=hybird"])
    with pytest.raises(ValueError, match="'checkpoint': unknown pretrained model 'hybird'; available"):
        evaluate(cfg, tmp_path / "bad", echo=False)
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize(
    "value, is_name",
    [
        ("hybrid", True),
        ("no_guidance", True),
        ("models/hybrid.pt", False),
        ("hybrid.pt", False),
        ("./hybrid", False),
    ],
)
def test_a_checkpoint_value_without_folder_or_suffix_is_a_name(value, is_name):
    assert is_pretrained_name(value) is is_name


PRESETS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
RECIPE_GROUPS = ("map", "env", "guidance", "reward", "fov", "model", "algo", "imitation")
RECIPE_TRAIN_KEYS = ("imitation", "total_frames", "frames_per_batch", "num_envs", "eval_every")


@pytest.mark.parametrize("name", PRESETS)
def test_each_shipped_model_names_its_preset_and_was_trained_as_it_says(name):
    """``models/<name>.pt`` stores ``experiment: <name>``, and ``+experiment=<name>`` composes the recipe
    its stored config records: every key it stores in the recipe groups, the train budget and cadence
    keys and the seed (keys added to the schema after a model was trained are absent from its config)."""
    stored = torch.load(MODELS / f"{name}.pt", weights_only=True)["config"]
    assert stored["experiment"] == name
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        preset = OmegaConf.to_container(compose("config", overrides=[f"+experiment={name}"]), resolve=True)
    for group in RECIPE_GROUPS:
        then, now = flatten(stored.get(group, {})), flatten(preset[group])
        assert {k: now.get(k, "<unset>") for k in then} == then, group
    for key in RECIPE_TRAIN_KEYS:
        assert stored["train"][key] == preset["train"][key], key
    assert stored["seed"] == preset["seed"]
