"""Rollout evaluation: pose sources, agents, the batched rollout loop, metrics, results and plots.

The names below load their module on first use, so that rollout worker processes, which need only
the episode logic and the simulator, do not import torch and torchmetrics (seconds on a small machine).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "EpisodeResult": "episode", "EpisodeSpec": "episode",
    "NavigationMetrics": "metrics", "TAU_C": "metrics", "TAU_D": "metrics", "episode_outcomes": "metrics",
    "GroundTruthPose": "pose_sources", "NoisyPose": "pose_sources", "make_pose_source": "pose_sources",
    "register_pose_source": "pose_sources",
    "RolloutProtocol": "protocol",
    "completed_episodes": "results", "recompute_metrics": "results", "scalars": "results",
    "Observation": "rollout", "SceneAssets": "rollout", "evaluate_episodes": "rollout", "run_episodes": "rollout",
    "FloDiffAgent": "agents", "LocAStarAgent": "agents",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'flona.evaluation' has no attribute {name!r}")
    return getattr(importlib.import_module(f"flona.evaluation.{_EXPORTS[name]}"), name)
