"""Training samples from expert episodes: a random frame t, its context, the next H_p positions as
the action target and a goal resampled at random further along the same episode (FACTS 1, 2).

A sample is a dict of arrays (the batch contract of the policies, before collation):
``obs_images`` (C+1, 3, S, S), ``floor_plan`` (3, S, S), ``position`` (2,) m, ``yaw`` () rad,
``heading_point`` (2,) m, ``goal`` (2,) m, ``waypoints`` (H_p, 2) m in the robot frame at t,
``distance`` () frames or metres to the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flona.data.episodes import trajectory_yaws
from flona.data.reader import FloNaDataset
from flona.data.transforms import prepare_image


@dataclass(frozen=True)
class SegmentConfig:
    context_size: int = 3  # past frames besides the current one
    horizon: int = 32  # H_p predicted positions
    image_size: int = 96  # frames and floor plan are resized to S x S
    goal_min_offset: int | None = None  # frames ahead of t; None = horizon
    goal_max_offset: int | None = None  # None = up to the end of the episode
    distance_unit: str = "frames"  # frames (the authors' code) | metres (along the path)

    def __post_init__(self):
        if self.context_size < 0 or self.horizon < 1 or self.image_size < 16:
            raise ValueError("data: context_size >= 0, horizon >= 1 and image_size >= 16 are required")
        if self.distance_unit not in ("frames", "metres"):
            raise ValueError(f"data.distance_unit must be 'frames' or 'metres', got {self.distance_unit!r}")
        if self.goal_max_offset is not None and self.goal_max_offset < self.min_offset:
            raise ValueError(f"data.goal_max_offset ({self.goal_max_offset}) < goal_min_offset ({self.min_offset})")

    @property
    def min_offset(self) -> int:
        return self.horizon if self.goal_min_offset is None else self.goal_min_offset


def to_robot_frame(points: np.ndarray, position: np.ndarray, yaw: float) -> np.ndarray:
    """(..., 2) world metres -> robot frame at (position, yaw): R(-yaw) (p - position)."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(points) - position
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


class SegmentSampler:
    """Draws samples from one dataset; floor plans are prepared once per scene and kept."""

    def __init__(self, dataset: FloNaDataset, cfg: SegmentConfig):
        self.ds, self.cfg = dataset, cfg
        self._plans: dict[str, np.ndarray] = {}
        self._trajs: dict[tuple[str, int], np.ndarray] = {}

    def episodes(self, split: str) -> list[tuple[str, int]]:
        """(scene, traj id) of every episode of ``split`` long enough for one sample."""
        out = []
        for entry in self.ds.scenes(split):
            for k in self.ds.trajectory_ids(entry.name):
                if len(self.trajectory(entry.name, k)) > self.cfg.min_offset:
                    out.append((entry.name, k))
        return out

    def trajectory(self, scene: str, k: int) -> np.ndarray:
        if (scene, k) not in self._trajs:
            self._trajs[(scene, k)] = self.ds.trajectory(scene, k)
        return self._trajs[(scene, k)]

    def floor_plan(self, scene: str) -> np.ndarray:
        if scene not in self._plans:
            self._plans[scene] = prepare_image(self.ds.floor_plan(scene), self.cfg.image_size, square="pad")
        return self._plans[scene]

    def draw_indices(self, rng: np.random.Generator, length: int) -> tuple[int, int]:
        """(t, goal index) with the goal between min and max offset ahead of t, inside the episode."""
        lo = self.cfg.min_offset
        t = int(rng.integers(0, length - lo))
        hi = length - 1 - t if self.cfg.goal_max_offset is None else min(self.cfg.goal_max_offset, length - 1 - t)
        return t, t + int(rng.integers(lo, hi + 1))

    def sample(self, scene: str, k: int, t: int, g: int) -> dict[str, np.ndarray]:
        cfg, traj = self.cfg, self.trajectory(scene, k)
        T = len(traj)
        yaw = float(trajectory_yaws(traj[t:t + 1])[0])
        future = traj[np.minimum(np.arange(t + 1, t + 1 + cfg.horizon), T - 1), :2]
        context = [max(i, 0) for i in range(t - cfg.context_size, t + 1)]
        frames = np.stack([prepare_image(self.ds.frame(scene, k, i), cfg.image_size) for i in context])
        if cfg.distance_unit == "frames":
            distance = float(g - t)
        else:
            distance = float(np.linalg.norm(np.diff(traj[t:g + 1, :2], axis=0), axis=1).sum())
        return {
            "obs_images": frames,
            "floor_plan": self.floor_plan(scene),
            "position": traj[t, :2].astype(np.float32),
            "yaw": np.float32(yaw),
            "heading_point": traj[t, 2:4].astype(np.float32),
            "goal": traj[g, :2].astype(np.float32),
            "waypoints": to_robot_frame(future, traj[t, :2], yaw).astype(np.float32),
            "distance": np.float32(distance),
        }
