"""Two obstacles that block each other for good, and the frozen-obstacle escape that gets past them.

A corridor two cells wide; the obstacles walk A -> B and B -> A, so each wants the other's cell from the
first step, and a blocked obstacle at the end of its route turns straight back: neither ever moves.
``field_replan`` keeps off the cells next to them and waits until the episode times out; wrapped in the
escape (``eval.escape_after=5`` here, so that the picture is short) it passes beside them. Writes
``docs/figures/escape_deadlock_alone.gif`` / ``.png`` and ``docs/figures/escape_deadlock.gif`` / ``.png``
and prints both outcomes:

    python results/diagnosis/escape/deadlock.py
"""

from __future__ import annotations

from pathlib import Path

import hybridnav
from hybridnav.config import world_settings
from hybridnav.env.grid_env import GridNavEnv
from hybridnav.maps import parse_ascii_map
from hybridnav.planning import astar
from hybridnav.rendering import save_episode
from hybridnav.rollout.escape import FrozenEscape
from hybridnav.rollout.policies import FieldReplanPolicy
from hybridnav.rollout.runner import outcome_title, run_episodes
from hybridnav.worlds import make_world

DEADLOCK = """
##########
S...AB...G
..........
##########
"""
FIGURES = Path(__file__).resolve().parents[3] / "docs" / "figures"


def env() -> GridNavEnv:
    blocked, marks = parse_ascii_map(DEADLOCK)
    routes = [astar(blocked, marks[a], marks[b]) for a, b in (("A", "B"), ("B", "A"))]
    world = make_world(blocked, marks["S"], marks["G"], routes=routes)
    settings = world_settings(hybridnav.compose(["fov.size=15", "fov.stack=1"], config_name="eval"))
    return GridNavEnv(settings, num_envs=1, worlds=world)


def main() -> None:
    for name, policy in (("alone", FieldReplanPolicy()), ("escape", FrozenEscape(FieldReplanPolicy(), 5, 6))):
        result = run_episodes(env(), policy, 1, record=1)
        stem = FIGURES / ("escape_deadlock_alone" if name == "alone" else "escape_deadlock")
        save_episode(result.traces[0], stem.with_suffix(".gif"), stem.with_suffix(".png"), cell_px=32, fps=6)
        print(name, outcome_title(policy.name, result.records[0]))


if __name__ == "__main__":
    main()
