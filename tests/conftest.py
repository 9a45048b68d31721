"""Shared helpers: compose the real Hydra config tree and build hand-made worlds."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from hybridnav.compose import VERSION_BASE
from hybridnav.config import world_settings

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
MAPS = ROOT / "data" / "movingai"
#: a training run small enough for a test: 10 x 10 maps, 16 envs, 256-frame batches, one thread
TINY_RUN = [
    "map.height=10",
    "map.width=10",
    "map.pool_size=8",
    "map.pool_reuse=4",
    "train.num_envs=16",
    "train.frames_per_batch=256",
    "train.num_threads=1",
    "train.progress=lines",
]


def compose_cfg(*overrides: str, config_name: str = "config"):
    """The composed root config, exactly as ``train.py`` would see it."""
    with initialize_config_dir(config_dir=str(CONF), version_base=VERSION_BASE):
        return compose(config_name, overrides=list(overrides))


def compose_eval(*overrides: str):
    """The composed ``eval.py`` root config (``conf/eval.yaml``), progress bar off."""
    with initialize_config_dir(config_dir=str(CONF), version_base=VERSION_BASE):
        return compose("eval", overrides=["eval.progress=false", *overrides])


def settings(*overrides: str):
    return world_settings(compose_cfg(*overrides))


@pytest.fixture
def small_cfg():
    """A quick dynamic config: small pool, paper map size."""
    return compose_cfg("map.pool_size=16")
