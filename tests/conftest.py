"""Shared helpers: compose the real Hydra config tree and build hand-made worlds."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from hybridnav.config import world_settings

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
MAPS = ROOT / "data" / "movingai"


def compose_cfg(*overrides: str, config_name: str = "config"):
    """The composed root config, exactly as ``train.py`` would see it."""
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name, overrides=list(overrides))


def compose_eval(*overrides: str):
    """The composed ``eval.py`` root config (``conf/eval.yaml``), progress bar off."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("eval", overrides=["eval.progress=false", *overrides])


def settings(*overrides: str):
    return world_settings(compose_cfg(*overrides))


@pytest.fixture
def small_cfg():
    """A quick dynamic config: small pool, paper map size."""
    return compose_cfg("map.pool_size=16")
