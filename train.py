"""Train a local planner: ``python train.py [group=option ...] [key=value ...]`` (README, "Training")."""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from hybridnav.cli import run_main, user_errors
from hybridnav.compose import VERSION_BASE
from hybridnav.training import train
from hybridnav.training.requeue import hand_over
from hybridnav.training.sweep import register_resolvers

register_resolvers()  # hydra.sweep.subdir uses ${hybridnav_job_dirname:...}

EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143, "SIGUSR2": 140}  # 128 + the signal number


@hydra.main(config_path="conf", config_name="config", version_base=VERSION_BASE)
def main(cfg: DictConfig) -> float | None:
    with user_errors():  # a bad config value, map or resume file: "error: ..." and exit 2
        result = train(cfg, HydraConfig.get().runtime.output_dir)
    if result.stopped_by is not None:  # checkpoint written; a signal also ends a sweep
        hand_over(result.stopped_by, cfg.train.resume)  # under submitit: requeue (does not return)
        sys.exit(EXIT_CODES[result.stopped_by])
    return result.best_eval_success  # the sweep objective


if __name__ == "__main__":
    run_main(main)  # a config Hydra cannot compose: "error: ..." and exit 2 as well
