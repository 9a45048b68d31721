"""Bad input is rejected before any work starts, with the key or file and the value named."""

from __future__ import annotations

import pytest
from hydra.errors import ConfigCompositionException

from hybridnav.env import make_env

from conftest import compose_cfg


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
        ("reward.r1=nan", r"reward\.r1"),
        ("map.kind=hexagonal", r"map\.kind.*hexagonal"),
        ("env.collision_ends_episode=maybe", r"env\.collision_ends_episode.*maybe"),
        ("+env.speed=2", r"env\.speed"),
        ("fov.size=abc", r"fov\.size.*abc"),
    ],
)
def test_bad_values_name_the_key_and_value(override, match):
    with pytest.raises(ValueError, match=match):
        make_env(compose_cfg(override), num_envs=1)


def test_unknown_group_option_is_rejected_by_hydra():
    with pytest.raises(ConfigCompositionException, match="hexagonal"):
        compose_cfg("map=hexagonal")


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
