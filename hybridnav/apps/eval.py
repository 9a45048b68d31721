"""``hybridnav-eval policy=... [key=value ...]`` (``python eval.py`` in a clone): evaluate a policy.

See docs/evaluation.md. All logic lives in :mod:`hybridnav.evaluation`; this is the Hydra app around it.
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from hybridnav.cli import run_main, user_errors
from hybridnav.compose import VERSION_BASE, find_config_dir
from hybridnav.evaluation import evaluate
from hybridnav.training.sweep import register_resolvers

register_resolvers()  # hydra.sweep.subdir uses ${hybridnav_sweep_dirname:...}


def task(cfg: DictConfig) -> None:
    """One evaluation of the composed config; writes eval.json into the run directory."""
    hc = HydraConfig.get()
    with user_errors():  # a bad config value, map or checkpoint: "error: ..." and exit 2
        evaluate(cfg, hc.runtime.output_dir, overrides=list(hc.overrides.task))


def main() -> None:
    """The console entry point: Hydra's command line (overrides, ``-m``, ``--help``) on ``conf/eval.yaml``."""
    with user_errors():  # the config tree not found: "error: ..." and exit 2
        conf = str(find_config_dir())
    app = hydra.main(config_path=conf, config_name="eval", version_base=VERSION_BASE)(task)
    run_main(app)  # a config Hydra cannot compose: "error: ..." and exit 2 as well
