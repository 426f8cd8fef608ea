"""Training samples from expert episodes: a random frame t, its context, the next H_p positions as
the action target and a goal resampled at random further along the same episode (FACTS 1, 2).

Off-path episodes of generated worlds (``FloNaDataset.recovery_episodes``) start beside the expert
path, turned away from it; their samples keep the goal of the episode they came from.

A sample is the policy's input keys (``data.inputs.PolicyInputs``) and its labels: ``waypoints``
(H_p, 2) m in the robot frame at t, held at the goal once it is reached, ``distance`` () frames
or metres to the goal, and with ``obstacle_columns`` > 0 ``obstacle_depths`` (N,) m: the distance to the
nearest obstacle of the traversability map along each of frame t's N column rays, capped at the range
the route memory reads sightings in (``inputs.seen_range`` + ``plan_margin``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flona.data.episodes import trajectory_yaws
from flona.data.inputs import InputConfig, PolicyInputs, to_robot_frame
from flona.data.reader import FloNaDataset


@dataclass(frozen=True)
class SegmentConfig:
    context_size: int = 3  # past frames besides the current one
    horizon: int = 32  # H_p predicted positions
    image_size: int = 96  # frames and floor plan are resized to S x S
    goal_min_offset: int | None = None  # frames ahead of t; None = horizon
    goal_max_offset: int | None = None  # None = up to the end of the episode
    distance_unit: str = "frames"  # frames (the authors' code) | metres (along the path)
    recovery_episodes: bool = False  # also draw from the off-path episodes of generated worlds
    recovery_share: float = 0.25  # share of an epoch's samples drawn from off-path episodes
    recovery_start_prob: float = 0.5  # of an off-path episode's samples, the share at its turned first frame
    inputs: InputConfig = field(default_factory=InputConfig)
    pose_noise_std: float = 0.0  # metres on x and on y of the input pose of training samples (0: the true pose)
    obstacle_columns: int = 0  # > 0: samples carry obstacle_depths of this many columns (the obstacle head's labels)

    def __post_init__(self):
        if self.context_size < 0 or self.horizon < 1 or self.image_size < 16:
            raise ValueError("data: context_size >= 0, horizon >= 1 and image_size >= 16 are required")
        if self.distance_unit not in ("frames", "metres"):
            raise ValueError(f"data.distance_unit must be 'frames' or 'metres', got {self.distance_unit!r}")
        if self.min_offset < 1:
            raise ValueError(f"data.goal_min_offset must be >= 1, got {self.goal_min_offset}")
        if self.goal_max_offset is not None and self.goal_max_offset < self.min_offset:
            raise ValueError(f"data.goal_max_offset ({self.goal_max_offset}) < goal_min_offset ({self.min_offset})")
        if not 0.0 <= self.recovery_start_prob <= 1.0:
            raise ValueError(f"data.recovery_start_prob must lie in [0, 1], got {self.recovery_start_prob}")
        if not 0.0 <= self.recovery_share < 1.0:
            raise ValueError(f"data.recovery_share must lie in [0, 1), got {self.recovery_share}")
        if not (np.isfinite(self.pose_noise_std) and self.pose_noise_std >= 0):
            raise ValueError(f"data.pose_noise_std must be a number >= 0 (metres), got {self.pose_noise_std}")
        if not isinstance(self.obstacle_columns, int) or self.obstacle_columns < 0:
            raise ValueError(f"data.obstacle_columns must be an integer >= 0, got {self.obstacle_columns!r}")

    @property
    def min_offset(self) -> int:
        return self.horizon if self.goal_min_offset is None else self.goal_min_offset


class SegmentSampler:
    """Draws samples from one dataset; trajectories, floor plans and route grids are kept once read."""

    def __init__(self, dataset: FloNaDataset, cfg: SegmentConfig):
        self.ds, self.cfg = dataset, cfg
        self.inputs = PolicyInputs(cfg.inputs, cfg.image_size)
        self._trajs: dict[tuple[str, int], np.ndarray] = {}
        self._maps: dict[str, tuple[np.ndarray, object]] = {}
        self._obstacles: dict[str, tuple[np.ndarray, float]] = {}  # scene -> (traversability map, camera fov)
        self.recovery: dict[tuple[str, int], dict] = {}  # off-path episode -> its goal and frames to it

    def episodes(self, split: str) -> list[tuple[str, int]]:
        """(scene, traj id) of every episode of ``split`` long enough for one sample (off-path episodes
        too with ``recovery_episodes``)."""
        out = []
        for entry in self.ds.scenes(split):
            recovery = self.ds.recovery_episodes(entry.name)
            for k in self.ds.trajectory_ids(entry.name):
                if k in recovery:
                    if self.cfg.recovery_episodes and len(self.trajectory(entry.name, k)) > 1:
                        self.recovery[(entry.name, k)] = recovery[k]
                        out.append((entry.name, k))
                elif len(self.trajectory(entry.name, k)) > self.cfg.min_offset:
                    out.append((entry.name, k))
        return out

    def trajectory(self, scene: str, k: int) -> np.ndarray:
        if (scene, k) not in self._trajs:
            self._trajs[(scene, k)] = self.ds.trajectory(scene, k)
        return self._trajs[(scene, k)]

    def scene_map(self, scene: str):
        """(floor plan (H, W) uint8, its MapFrame), read once."""
        if scene not in self._maps:
            self._maps[scene] = (self.ds.floor_plan(scene), self.ds.map_frame(scene))
        return self._maps[scene]

    def scene_obstacles(self, scene: str) -> tuple[np.ndarray, float]:
        """(traversability map (H, W) uint8, the camera's horizontal fov in degrees), read once."""
        if scene not in self._obstacles:
            meta = self.ds.scene_meta(scene) or {}
            self._obstacles[scene] = (self.ds.trav_map(scene), float(meta.get("camera", {}).get("fov", 45.0)))
        return self._obstacles[scene]

    def obstacle_depths(self, scene: str, k: int, t: int, fov: float | None = None) -> np.ndarray:
        """(obstacle_columns,) float32 metres from frame t's true pose to the nearest obstacle along each column
        ray (left to right) over ``fov`` degrees (None: the camera's), capped at the sensor's range."""
        trav, camera_fov = self.scene_obstacles(scene)
        fov = camera_fov if fov is None else fov
        traj = self.trajectory(scene, k)
        pose = np.array([*traj[t, :2], trajectory_yaws(traj[t:t + 1])[0]])
        _, frame = self.scene_map(scene)
        return self.inputs.obstacle_depths(scene, trav, frame, pose, self.cfg.obstacle_columns, fov).astype(np.float32)

    def seen_route_grid(self, scene: str, k: int, t: int, position: np.ndarray, goal: np.ndarray):
        """The route grid of sample (scene, k, t) going round what a perfect sensor saw from frames t,
        t - seen_every, ... of the episode (``inputs.seen_every``); None when it is 0, or when nothing seen
        touches the route from ``position`` to ``goal`` (costs off the best route leave it the best)."""
        every = self.inputs.cfg.seen_every
        if not (every and self.inputs.cfg.uses_route):
            return None
        trav, fov = self.scene_obstacles(scene)
        plan, frame = self.scene_map(scene)
        traj = self.trajectory(scene, k)
        frames = np.arange(t, -1, -every)[::-1]
        poses = np.column_stack([traj[frames, :2], trajectory_yaws(traj[frames])])
        seen = self.inputs.seen_from(scene, plan, trav, frame, poses, fov)
        penalty = self.inputs.sighting_penalty(scene, plan, frame, seen)
        if not penalty.any():
            return None
        grid = self.inputs.route_grid(scene, plan, frame)
        on_route = grid.cell_indices(grid.route(position, goal, smooth=False))
        return grid.with_penalty(penalty) if penalty[on_route[on_route >= 0]].any() else None

    def draw_indices(self, rng: np.random.Generator, length: int, recovery: dict | None = None) -> tuple[int, int]:
        """(t, goal index) with the goal between min and max offset ahead of t, inside the episode. An
        off-path episode's goal is its own (index ``frames_to_goal - 1``, possibly beyond its frames)."""
        if recovery is not None:
            last = int(recovery["frames_to_goal"]) - 1
            # the targets must lie on the frames there are, unless the goal is among them
            latest = length - 1 if last <= length - 1 else max(0, length - 1 - self.cfg.horizon)
            t = 0 if rng.random() < self.cfg.recovery_start_prob else int(rng.integers(0, latest + 1))
            return t, last
        lo = self.cfg.min_offset
        t = int(rng.integers(0, length - lo))
        hi = length - 1 - t if self.cfg.goal_max_offset is None else min(self.cfg.goal_max_offset, length - 1 - t)
        return t, t + int(rng.integers(lo, hi + 1))

    def labels(self, scene: str, k: int, t: int, g: int) -> tuple[float, np.ndarray, np.ndarray, float]:
        """(yaw at t, goal (2,) m, waypoints (H_p, 2) robot-frame m, distance) of one sample, without images."""
        cfg, traj = self.cfg, self.trajectory(scene, k)
        T = len(traj)
        recovery = self.recovery.get((scene, k))
        goal = np.asarray(recovery["goal"], np.float64) if recovery is not None else traj[g, :2]
        yaw = float(trajectory_yaws(traj[t:t + 1])[0])
        future = traj[np.minimum(np.arange(t + 1, t + 1 + cfg.horizon), min(g, T - 1)), :2]
        if cfg.distance_unit == "frames":
            distance = float(g - t)
        elif g < T:
            distance = float(np.linalg.norm(np.diff(traj[t:g + 1, :2], axis=0), axis=1).sum())
        else:  # an off-path episode whose goal lies beyond its frames: frames are spaced evenly
            spacing = float(np.linalg.norm(np.diff(traj[:, :2], axis=0), axis=1).mean())
            distance = (g - t) * spacing
        return yaw, goal, to_robot_frame(future, traj[t, :2], yaw).astype(np.float32), distance

    def pose_offset(self, rng: np.random.Generator) -> np.ndarray | None:
        """(2,) metres of Gaussian noise for one training sample's input pose; None (no draw) without noise."""
        std = self.cfg.pose_noise_std
        return rng.normal(0.0, std, 2) if std > 0 else None

    def sample(self, scene: str, k: int, t: int, g: int, images: bool = True,
               pose_offset: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The sample at frame t with its goal at index g; ``images=False`` leaves out the frames and the
        floor plan (the labels and the pose / goal / route inputs only, cheap to draw in thousands).
        ``pose_offset`` (2,) metres moves the pose the inputs are built from, as a noisy pose estimate would
        (the heading is kept); the labels stay the true motion in the robot frame, which is what the robot
        executes whatever its estimate."""
        traj = self.trajectory(scene, k)
        yaw, goal, waypoints, distance = self.labels(scene, k, t, g)
        plan, frame = self.scene_map(scene)
        shift = np.zeros(2) if pose_offset is None else np.asarray(pose_offset, np.float64)
        sample = self.inputs.without_frames(scene, plan, frame, traj[t, :2] + shift, yaw, goal,
                                            heading_point=traj[t, 2:4] + shift,
                                            route_grid=self.seen_route_grid(scene, k, t, traj[t, :2] + shift, goal))
        if images:
            context = [max(i, 0) for i in range(t - self.cfg.context_size, t + 1)]
            sample["obs_images"] = np.stack([self.inputs.frame(self.ds.frame(scene, k, i)) for i in context])
            if self.cfg.obstacle_columns:
                sample["obstacle_depths"] = self.obstacle_depths(scene, k, t)
        else:
            del sample["floor_plan"]
        sample["waypoints"] = waypoints
        sample["distance"] = np.float32(distance)
        return sample
