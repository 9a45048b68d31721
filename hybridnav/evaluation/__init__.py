"""Evaluation: `eval.py` over seeded pools of worlds (:func:`evaluate`), its settings, reports and curves;
the policies, the episode runner and the metrics it runs are :mod:`hybridnav.rollout`."""

from hybridnav.evaluation.evaluate import build_policy, evaluate, load_learned_policy
from hybridnav.evaluation.settings import EvalSettings, PolicySettings, eval_settings
from hybridnav.rollout.metrics import EpisodeRecord, summarize, wilson_interval
from hybridnav.rollout.policies import (
    AStarFollower,
    AStarReplan,
    FieldReplanPolicy,
    FovReplanPolicy,
    GoalReplanPolicy,
    LearnedPolicy,
    Policy,
    RandomPolicy,
    ReactivePolicy,
)
from hybridnav.rollout.runner import RunResult, run_episodes

__all__ = [
    "AStarFollower",
    "AStarReplan",
    "FovReplanPolicy",
    "EpisodeRecord",
    "FieldReplanPolicy",
    "GoalReplanPolicy",
    "EvalSettings",
    "LearnedPolicy",
    "Policy",
    "PolicySettings",
    "RandomPolicy",
    "ReactivePolicy",
    "RunResult",
    "build_policy",
    "eval_settings",
    "evaluate",
    "load_learned_policy",
    "run_episodes",
    "summarize",
    "wilson_interval",
]
