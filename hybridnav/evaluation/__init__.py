"""Evaluation: policies (classical and learned), the episode runner, metrics, reports."""

from hybridnav.evaluation.evaluate import build_policy, evaluate, load_learned_policy
from hybridnav.evaluation.metrics import EpisodeRecord, summarize, wilson_interval
from hybridnav.evaluation.policies import (
    AStarFollower,
    AStarReplan,
    FovReplanPolicy,
    LearnedPolicy,
    Policy,
    RandomPolicy,
    ReactivePolicy,
)
from hybridnav.evaluation.runner import RunResult, run_episodes
from hybridnav.evaluation.settings import EvalSettings, PolicySettings, eval_settings

__all__ = [
    "AStarFollower",
    "AStarReplan",
    "FovReplanPolicy",
    "EpisodeRecord",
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
