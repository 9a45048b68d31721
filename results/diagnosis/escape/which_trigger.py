"""Print every escape start of an ``eval.py`` run with the robot's still steps, to tell the two triggers.

``python results/diagnosis/escape/which_trigger.py <eval.py overrides>`` runs the same episodes as
``python eval.py <overrides>`` (its ``episodes.csv`` and ``eval.json`` go to ``--out``, default
``/tmp/which_trigger``) and prints, for each escape start, the env, the episode's step and how many steps
the robot had stood on its cell. A start with the robot still for ``eval.escape_after`` steps or more
beside obstacles is the frozen-obstacle trigger's; the cycle trigger starts with nothing within two cells.
"""

import importlib
import sys

from hydra import compose, initialize_config_dir

from hybridnav.compose import find_config_dir
from hybridnav.rollout.escape import FrozenEscape

evaluation = importlib.import_module("hybridnav.evaluation.evaluate")  # the module, not the function


class Logged(FrozenEscape):
    """The escape, printing its starts."""

    def act(self, env, td, active):
        before = self.left.clone() if self._n == env.num_envs else None
        action = super().act(env, td, active)
        if before is not None:
            started = (before == 0) & (self.left == self.steps - 1)
            steps = env.state().steps
            for i in started.nonzero().flatten().tolist():
                print(f"env {i} step {int(steps[i])} robot still {int(self.robot_still[i])} steps")
        return action


def main(argv: list[str]) -> None:
    out = "/tmp/which_trigger"
    if argv[:1] == ["--out"]:
        out, argv = argv[1], argv[2:]
    evaluation.FrozenEscape = Logged
    with initialize_config_dir(str(find_config_dir()), version_base=None):
        cfg = compose("eval", overrides=argv)
    evaluation.evaluate(cfg, out, echo=False, overrides=argv)


if __name__ == "__main__":
    main(sys.argv[1:])
