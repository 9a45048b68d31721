"""``hybridnav-train [group=option ...] [key=value ...]`` (``python train.py`` in a clone): train a planner.

See docs/training.md. All logic lives in :mod:`hybridnav.training`; this is the Hydra app around it.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from hybridnav.cli import run_main, user_errors
from hybridnav.compose import VERSION_BASE, find_config_dir
from hybridnav.training import train
from hybridnav.training.requeue import hand_over
from hybridnav.training.sweep import register_resolvers

register_resolvers()  # hydra.sweep.subdir uses ${hybridnav_job_dirname:...}

EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143, "SIGUSR2": 140}  # 128 + the signal number


def task(cfg: DictConfig) -> float | None:
    """One training run of the composed config; returns the sweep objective (best eval success)."""
    with user_errors():  # a bad config value, map or resume file: "error: ..." and exit 2
        result = train(cfg, HydraConfig.get().runtime.output_dir)
    if result.stopped_by is not None:  # checkpoint written; a signal also ends a sweep
        hand_over(result.stopped_by, cfg.train.resume)  # under submitit: requeue (does not return)
        sys.exit(EXIT_CODES[result.stopped_by])
    return result.best_eval_success


def main() -> None:
    """The console entry point: Hydra's command line (overrides, ``-m``, ``--help``) on conf/config.yaml."""
    with user_errors():  # the config tree not found: "error: ..." and exit 2
        conf = str(find_config_dir())
    app = hydra.main(config_path=conf, config_name="config", version_base=VERSION_BASE)(task)
    run_main(app)  # a config Hydra cannot compose: "error: ..." and exit 2 as well
