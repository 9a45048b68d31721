"""Bad input is rejected before any work starts, with the key or file and the value named."""

from __future__ import annotations

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from hybridnav.cli import composition_error_message
from hybridnav.config import flatten, obs_shape, world_settings
from hybridnav.env import make_env
from hybridnav.training.config import run_settings

from conftest import CONF, compose_cfg


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("map.static_density=1.0", r"map\.static_density.*1\.0"),
        ("map.static_density=-0.1", r"map\.static_density.*-0\.1"),
        ("env.dynamic_density=1.5", r"env\.dynamic_density.*1\.5"),
        ("env.dynamic_density=-0.01", r"env\.dynamic_density"),
        ("env.p_wait=2", r"env\.p_wait.*2"),
        ("fov.size=8", r"fov\.size.*8"),
        ("fov.size=1", r"fov\.size.*1"),
        ("fov.stack=0", r"fov\.stack.*0"),
        ("env.max_steps=0", r"env\.max_steps.*0"),
        ("map.height=1", r"map\.height.*1"),
        ("map.pool_size=0", r"map\.pool_size.*0"),
        ("map.pool_reuse=0", r"map\.pool_reuse.*0"),
        ("map.workers=0", r"map\.workers.*0"),
        ("reward.r1=nan", r"reward\.r1"),
        ("map.kind=hexagonal", r"map\.kind.*hexagonal"),
        (
            "+env.speed=2",
            r"unknown config key 'env\.speed'",
        ),  # Hydra force-adds a "+" key; the schema refuses
    ],
)
def test_bad_values_name_the_key_and_value(override, match):
    with pytest.raises(ValueError, match=match):
        make_env(compose_cfg(override), num_envs=1)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            "env.collision_ends_episode=maybe",
            "config key 'env.collision_ends_episode' must be true or false, got 'maybe'",
        ),
        ("fov.size=abc", "config key 'fov.size' must be an integer, got 'abc'"),
        ("map.height=2.5", "config key 'map.height' must be an integer or null, got 2.5"),
        ("reward.r1=[1]", "config key 'reward.r1' must be a number, got [1]"),
        ("env.speed=2", "unknown config key 'env.speed' (known: ['name', 'dynamic_density', 'p_wait', "),
        ("eval.episodes=many", "config key 'eval.episodes' must be an integer, got 'many'"),
    ],
)
def test_wrong_types_and_unknown_keys_are_rejected_by_hydra_with_the_full_key(override, message):
    """The schema (hybridnav/config.py) is Hydra's: composing fails, and the CLI's one line names the key."""
    with pytest.raises(ConfigCompositionException) as info:
        compose_cfg(override, config_name="eval" if override.startswith("eval.") else "config")
    assert composition_error_message(info.value).startswith(message)


@pytest.mark.parametrize(
    ("node", "message"),
    [
        ({"fov": {"size": "abc"}}, "config key 'fov.size' must be an integer, got 'abc'"),
        ({"env": {"speed": 2}}, "unknown config key 'env.speed'"),
        ({"map": {"prefetch": "maybe"}}, "config key 'map.prefetch' must be true or false, got 'maybe'"),
        ({"map": {"height": None}}, "config key 'map.height' must be >= 2, got None"),
        ({"map": [1, 2]}, "config key 'map' must be a mapping, got [1, 2]"),
        ({"seed": 1.5}, "config key 'seed' must be an integer, got 1.5"),
    ],
)
def test_a_plain_dict_gets_the_same_schema(node, message):
    """A stored or hand-made config (no Hydra) is checked against the same dataclasses."""
    with pytest.raises(ValueError) as info:
        world_settings(node)
    assert str(info.value).startswith(message)


def test_both_roots_are_typed_by_their_schema():
    """The schema references in conf/ resolve to the schema dataclasses."""
    from omegaconf import OmegaConf

    from hybridnav.config import EvalConfig, FovSettings, MapSettings, PolicySettings, TrainConfig

    cfg = compose_cfg()
    assert OmegaConf.get_type(cfg) is TrainConfig and OmegaConf.get_type(cfg.map) is MapSettings
    ev = compose_cfg(config_name="eval")
    assert OmegaConf.get_type(ev) is EvalConfig and OmegaConf.get_type(ev.policy) is PolicySettings
    assert OmegaConf.get_type(compose_cfg("map=movingai", "fov=paper").fov) is FovSettings


def test_the_defaults_are_the_dataclass_defaults():
    s = world_settings({})
    assert s == world_settings(compose_cfg())
    assert obs_shape(s) == obs_shape(s.fov) == (6, 15, 15)


def test_unknown_group_option_is_rejected_by_hydra():
    with pytest.raises(ConfigCompositionException, match="hexagonal") as info:
        compose_cfg("map=hexagonal")
    assert composition_error_message(info.value) == (
        "unknown option map=hexagonal (config group 'map' has: maze, mix, movingai, random, rooms, warehouse)"
    )


def test_map_too_small_or_too_dense_for_the_obstacles():
    with pytest.raises(ValueError, match=r"free cells.*moving obstacles"):
        make_env(compose_cfg("map.height=4", "map.width=4", "env.dynamic_density=0.5"), num_envs=1)
    with pytest.raises(ValueError, match=r"cannot place start, goal"):
        make_env(
            compose_cfg("map.height=10", "map.width=10", "map.static_density=0.6", "env.dynamic_density=0.1")
        )


def test_missing_and_malformed_map_files(tmp_path):
    missing = tmp_path / "nope.map"
    with pytest.raises(FileNotFoundError, match="nope.map"):
        make_env(compose_cfg("map=movingai", f"map.path={missing}"))
    with pytest.raises(ValueError, match=r"map\.path"):
        make_env(compose_cfg("map=movingai"))
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.X.\n")
    with pytest.raises(ValueError, match=r"bad\.map.*line 6"):
        make_env(compose_cfg("map=movingai", f"map.path={bad}"))


def test_movingai_map_too_full_for_obstacles(tmp_path):
    tiny = tmp_path / "tiny.map"
    tiny.write_text("type octile\nheight 3\nwidth 3\nmap\n@@@\n@.@\n@@@\n")
    with pytest.raises(ValueError, match=r"tiny\.map.*1 free cells"):
        make_env(compose_cfg("map=movingai", f"map.path={tiny}", "env=static"))


def test_every_default_is_written_once():
    """A YAML option sets only keys whose value differs from the schema's default (the default lives in
    hybridnav/config.py alone), and the default option of a group sets nothing."""
    from omegaconf import OmegaConf

    from hybridnav.config import ALGO_SCHEMAS, ALGORITHMS, LOGGERS, MODEL_SCHEMAS, EvalConfig, TrainConfig

    def defaults(cls: type) -> dict:
        return OmegaConf.to_container(OmegaConf.structured(cls))

    root = defaults(TrainConfig) | defaults(EvalConfig)
    for path in sorted(CONF.rglob("*.yaml")):
        group = path.relative_to(CONF).parts[0] if path.parent != CONF else None
        if group in ("hydra", "experiment"):  # presets: see test_experiment_presets_name_their_recipe
            continue
        node = OmegaConf.to_container(OmegaConf.load(path)) or {}
        node.pop("defaults", None)
        node.pop("hydra", None)
        if group is None:
            assert set(node) <= {"seed"}, path  # conf/eval.yaml: seed: ${eval.seed}
            continue
        if group == "algo":
            schema = defaults(ALGO_SCHEMAS[ALGORITHMS[path.stem].family])
        elif group in ("model", "logger"):
            schema = defaults({"model": MODEL_SCHEMAS, "logger": LOGGERS}[group][path.stem])
        else:
            schema = root[group]
        for key, value in node.items():
            assert key in schema, (path, key)
            assert value != schema[key], f"{path}: {key}: {value!r} is the schema's default"


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")))
def test_experiment_presets_name_their_recipe(name):
    """``+experiment=<name>`` composes a valid config that records its preset's name and changes at
    least one key of the defaults (what a checkpoint's stored config then shows)."""
    cfg = compose_cfg(f"+experiment={name}")
    assert cfg.experiment == name
    run_settings(cfg)  # the whole config validates
    plain = OmegaConf.to_container(compose_cfg(), resolve=True)
    preset = OmegaConf.to_container(cfg, resolve=True)
    preset.pop("experiment")
    plain.pop("experiment")
    assert preset != plain


def test_the_defaults_are_the_paper_faithful_recipe():
    """A plain ``python train.py`` trains what ``+experiment=hybrid_paper`` (models/hybrid_paper.pt)
    trains: the two configs differ only in the preset's name, its seed and its thread count."""
    plain = flatten(OmegaConf.to_container(compose_cfg(), resolve=True))
    paper = flatten(OmegaConf.to_container(compose_cfg("+experiment=hybrid_paper"), resolve=True))
    differ = {k for k in set(plain) | set(paper) if plain.get(k) != paper.get(k)}
    assert differ == {"experiment", "seed", "train.num_threads"}
    assert plain["fov.moving_value"] == 2.0 and plain["algo.anneal_lr"] is True
    cfg = compose_cfg()
    assert cfg.train.imitation is None and cfg.env.action_mask == "none" and cfg.model.hidden == 128
