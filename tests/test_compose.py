"""hybridnav.compose: the project's Hydra config from Python, from any working directory."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig

import hybridnav
from hybridnav.compose import find_config_dir


def test_compose_from_another_cwd(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    cfg = hybridnav.compose()
    assert isinstance(cfg, DictConfig)
    assert cfg.env.name == "dynamic" and cfg.guidance.name == "on" and cfg.algo.name == "ppo"
    assert "hydra" not in cfg
    assert not GlobalHydra.instance().is_initialized()
    assert find_config_dir() == Path(hybridnav.__file__).resolve().parent.parent / "conf"


def test_overrides_applied(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    cfg = hybridnav.compose(["env=static", "guidance=off", "map.height=20", "seed=7"])
    assert cfg.env.name == "static" and cfg.env.dynamic_density == 0.0
    assert cfg.guidance.name == "off" and cfg.map.height == 20 and cfg.seed == 7
    ev = hybridnav.compose(["policy=astar_replan", "eval.episodes=3"], config_name="eval")
    assert ev.policy.name == "astar_replan" and ev.eval.episodes == 3 and ev.seed == ev.eval.seed


@pytest.mark.parametrize(
    "bad, named",
    [
        ("env=bogus", "env/bogus"),
        ("map.no_such_key=3", "map.no_such_key"),
        ("map.height", "map.height"),
    ],
)
def test_bad_override_names_it(bad, named):
    with pytest.raises(ValueError, match=named.replace(".", r"\.")):
        hybridnav.compose(["env=dynamic", bad])
    assert not GlobalHydra.instance().is_initialized()


def test_a_string_is_not_a_list_of_overrides():
    with pytest.raises(TypeError, match="list of strings"):
        hybridnav.compose("env=static")


def test_missing_config_dir_is_clear(tmp_path):
    with pytest.raises(ValueError, match="config"):
        hybridnav.compose([], config_dir=tmp_path)
    with pytest.raises(FileNotFoundError, match="not a folder"):
        hybridnav.compose([], config_dir=tmp_path / "absent")


def test_twice_in_a_row_gives_independent_configs():
    a = hybridnav.compose(["map.height=24"])
    b = hybridnav.compose(["map.height=24"])
    assert a == b and a is not b
    c = hybridnav.compose()
    assert c.map.height != 24


def test_inside_an_initialised_hydra(tmp_path):
    (tmp_path / "other.yaml").write_text("a: 1\n")
    with initialize_config_dir(config_dir=str(tmp_path), version_base="1.3"):
        cfg = hybridnav.compose(["env=static"])
        assert cfg.env.name == "static"
        # the caller's Hydra is back, on its own config tree
        assert GlobalHydra.instance().is_initialized()
        assert hydra_compose("other") == {"a": 1}
    assert not GlobalHydra.instance().is_initialized()


def test_make_env_takes_overrides():
    env = hybridnav.make_env(["env=static", "map.height=12", "map.width=12", "map.pool_size=8"], num_envs=4)
    assert tuple(env.batch_size) == (4,)
    td = env.reset()
    assert td["observation"].shape == (4, 6, 15, 15)
    assert not (td["observation"] < 0).any()  # env=static: no moving obstacle in view
    with pytest.raises(ValueError, match="env/bogus"):
        hybridnav.make_env(["env=bogus"])
