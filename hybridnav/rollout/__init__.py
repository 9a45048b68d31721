"""Episodes of a policy on the batched env, and their scores: what training's evaluation and ``eval.py``
both run (the policies, the one episode runner, the outcome classes and the metrics)."""

from hybridnav.rollout.metrics import EpisodeRecord, summarize, wilson_interval
from hybridnav.rollout.policies import (
    CLASSICAL,
    LEARNED,
    POLICIES,
    AStarFollower,
    AStarReplan,
    FovReplanPolicy,
    LearnedPolicy,
    Policy,
    RandomPolicy,
    ReactivePolicy,
)
from hybridnav.rollout.runner import EvaluationSet, RunResult, run_episodes

__all__ = [
    "CLASSICAL",
    "LEARNED",
    "POLICIES",
    "AStarFollower",
    "AStarReplan",
    "EpisodeRecord",
    "EvaluationSet",
    "FovReplanPolicy",
    "LearnedPolicy",
    "Policy",
    "RandomPolicy",
    "ReactivePolicy",
    "RunResult",
    "run_episodes",
    "summarize",
    "wilson_interval",
]
