"""Where an agent's pose comes from during a rollout: the truth, the truth plus noise, or the localizer.

A pose source serves one episode at a time: ``reset(episode)`` at its start, then ``estimate`` before
each plan with the true pose and the current frame (and, for a source with ``frames_between`` > 0, at least
that many (true pose, frame) pairs from the waypoints passed since its last estimate). The rollout runs
several episodes at once and asks ``fork()`` for one independent instance per running episode.

``make_pose_source(cfg)`` builds one from a config node ``{name: <kind>, <builder keyword arguments>...}``
(``conf/pose/*.yaml``); the localizer's module (``localizer_pose``, which needs torch) is imported only
when asked for. New kinds register a builder under a name (``register_pose_source``).
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any, Callable, Protocol, Sequence

import numpy as np
from omegaconf import DictConfig, OmegaConf

from flona.evaluation.episode import EpisodeSpec, episode_seed


class PoseSource(Protocol):
    uses_images: bool  # whether ``estimate`` looks at the image (the rollout renders it only if someone does)

    def fork(self) -> "PoseSource":
        """An independent instance for another episode running at the same time (may share read-only parts)."""

    def reset(self, episode: EpisodeSpec) -> None:
        """Forget the previous episode; ``episode`` starts now."""

    def estimate(self, true_x: float, true_y: float, true_yaw: float, image: np.ndarray | None,
                 between: Sequence[tuple[tuple[float, float, float], np.ndarray]] = ()) -> tuple[float, float, float]:
        """(x, y) metres and yaw radians the agent believes in; ``image`` is the (R, R, 3) uint8 frame;
        ``between``: (true pose, frame) pairs since the last estimate, oldest first (only if ``frames_between``)."""


class GroundTruthPose:
    """The true pose."""

    uses_images = False

    def fork(self) -> "GroundTruthPose":
        return self

    def reset(self, episode: EpisodeSpec) -> None:
        pass

    def estimate(self, true_x, true_y, true_yaw, image=None, between=()) -> tuple[float, float, float]:
        return float(true_x), float(true_y), float(true_yaw)


class NoisyPose:
    """The true pose plus independent Gaussian noise at every estimate: ``noise_std`` metres on x and on y,
    ``yaw_noise_std`` radians on the yaw. The generator is re-seeded from (seed, episode) at each reset,
    so an episode's noise does not depend on which other episodes ran or in which order."""

    uses_images = False

    def __init__(self, noise_std: float = 0.1, yaw_noise_std: float = 0.0, seed: int = 0):
        if noise_std < 0 or yaw_noise_std < 0:
            raise ValueError(f"pose noise must be >= 0, got noise_std={noise_std}, yaw_noise_std={yaw_noise_std}")
        self.noise_std, self.yaw_noise_std, self.seed = float(noise_std), float(yaw_noise_std), int(seed)
        self.rng: np.random.Generator | None = None

    def fork(self) -> "NoisyPose":
        return NoisyPose(self.noise_std, self.yaw_noise_std, self.seed)

    def reset(self, episode: EpisodeSpec) -> None:
        self.rng = np.random.default_rng(episode_seed(self.seed, episode, "pose"))

    def estimate(self, true_x, true_y, true_yaw, image=None, between=()) -> tuple[float, float, float]:
        if self.rng is None:
            raise RuntimeError("NoisyPose.estimate before reset(episode)")
        dx, dy = self.rng.normal(0.0, self.noise_std, 2) if self.noise_std > 0 else (0.0, 0.0)
        dyaw = self.rng.normal(0.0, self.yaw_noise_std) if self.yaw_noise_std > 0 else 0.0
        return float(true_x + dx), float(true_y + dy), float(true_yaw + dyaw)


POSE_SOURCES: dict[str, Callable[..., PoseSource] | str] = {
    "gt": GroundTruthPose, "noisy": NoisyPose,
    "localizer": "flona.evaluation.localizer_pose:LocalizerPose",  # "module:attribute", imported on demand
}


def register_pose_source(name: str, builder: Callable[..., PoseSource]) -> None:
    """Make ``make_pose_source({name: <name>, ...})`` call ``builder(**the other keys)``."""
    if name in POSE_SOURCES and POSE_SOURCES[name] is not builder:
        raise ValueError(f"pose source {name!r} is already registered")
    POSE_SOURCES[name] = builder


def make_pose_source(cfg: Any) -> PoseSource:
    """A pose source from ``{name: gt|noisy|<registered>, ...keyword arguments of its builder}``."""
    params = dict(OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else cfg)
    name = params.pop("name", None)
    if name not in POSE_SOURCES:
        raise ValueError(f"pose.name must be one of {sorted(POSE_SOURCES)}, got {name!r}")
    builder = POSE_SOURCES[name]
    if isinstance(builder, str):
        module, attribute = builder.split(":")
        builder = getattr(importlib.import_module(module), attribute)
    accepted = inspect.signature(builder).parameters
    unknown = sorted(set(params) - set(accepted))
    if unknown and not any(p.kind is p.VAR_KEYWORD for p in accepted.values()):
        raise ValueError(f"pose ({name}): unknown key(s) {unknown}; known keys: {sorted(accepted)}")
    return builder(**params)
