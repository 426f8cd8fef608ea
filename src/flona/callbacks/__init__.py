"""Lightning callbacks."""

from flona.callbacks.rollout import RolloutEvaluation

__all__ = ["RolloutEvaluation"]
