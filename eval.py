"""Evaluate a policy on seeded worlds: `python eval.py policy=astar_replan eval.episodes=200`.

See the README, "Evaluation". All logic lives in :mod:`hybridnav.evaluation`.
"""

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from hybridnav.cli import run_main, user_errors
from hybridnav.compose import VERSION_BASE
from hybridnav.evaluation import evaluate


@hydra.main(config_path="conf", config_name="eval", version_base=VERSION_BASE)
def main(cfg: DictConfig) -> None:
    hc = HydraConfig.get()
    with user_errors():  # a bad config value, map or checkpoint: "error: ..." and exit 2
        evaluate(cfg, hc.runtime.output_dir, overrides=list(hc.overrides.task))


if __name__ == "__main__":
    run_main(main)  # a config Hydra cannot compose: "error: ..." and exit 2 as well
