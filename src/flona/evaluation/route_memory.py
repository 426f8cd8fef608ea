"""What an episode's robot has met that the floor plan does not show, and a route grid that goes around it.

Route-cue agents (the route follower, FloDiff with the route cue) plan on the floor plan, which shows walls
only. ``RouteMemory`` remembers, per episode, two kinds of evidence of what else is there:

- **bumps** (``radius`` > 0): after a recovery turn the observation carries ``bump_bearing``, the blocked step's
  direction (what a bumper and the turn's odometry tell a robot); the bump is placed ``route_radius`` ahead of
  the robot along it and the route grid's cells within ``radius`` of it cost ``1 + weight`` times more;
- **sightings** (a ``sensor``): per image column, the distance to the nearest obstacle seen by the camera
  (``ObstacleSensor``: the oracle on the traversability map, or a network), placed in the world from the pose
  estimate; cells within ``seen_radius`` of a sighting nearer than ``sensor.max_range`` cost ``1 + seen_weight``
  times more. Sightings within ``wall_margin`` of a floor-plan wall are what the plan already shows (and would
  narrow its doors): they are left out. The camera looks ahead, so furniture is avoided before the robot
  reaches it.

Costs, not walls: where there is no other way the route still goes through (a wrong sighting cannot cut the
goal off). The grid is rebuilt only when a new cell is marked.
"""

from __future__ import annotations

from typing import Protocol

import cv2
import numpy as np

from flona.data.inputs import PolicyInputs
from flona.evaluation.rollout import Observation
from flona.localization.depth import column_angles
from flona.localization.raycast import RayCaster
from flona.map_frame import MapFrame
from flona.planning.route import RouteGrid


class ObstacleSensor(Protocol):
    angles: np.ndarray  # (N,) radians of the image columns from the heading, left positive
    max_range: float  # metres: sightings at or beyond it mean "nothing seen"

    def distances(self, observations: list[Observation]) -> np.ndarray:
        """(B, N) metres along each column's ray to the nearest obstacle (``max_range`` where none)."""


class OracleObstacles:
    """The perfect sensor, for reference: rays cast on the traversability map (furniture included) from the
    observation's pose estimate, ``columns`` columns over ``fov`` degrees. It sees through nothing but also
    misses nothing, even what is below the camera's view: an upper bound of what a column-depth network gives."""

    def __init__(self, trav_maps: dict[str, tuple[np.ndarray, MapFrame]], fov: float, columns: int = 40,
                 max_range: float = 3.0):
        self.angles, self.max_range = column_angles(columns, fov), float(max_range)
        self._casters = {scene: RayCaster(trav, frame, self.max_range) for scene, (trav, frame) in trav_maps.items()}

    def distances(self, observations: list[Observation]) -> np.ndarray:
        return np.stack([self._casters[o.scene].cast(o.position[None], o.yaw + self.angles)[0] for o in observations])


class NetworkObstacles:
    """A column-depth network trained on traversability depths (``+experiment=obstacle_depth``) as the sensor:
    the current frame's predicted planar depth per column, turned into the distance along the column's ray.
    Depths at or beyond ``max_range`` (where a network trained on 15 m is least sure) count as nothing seen."""

    uses_images = True

    def __init__(self, checkpoint, max_range: float = 3.0, device: str = "cpu", key: str = "checkpoint"):
        from flona.errors import CheckpointError
        from flona.localization.checkpoint import load_localizer

        self.trained = load_localizer(checkpoint, device, key)
        if self.trained.depth_map != "traversability":
            raise CheckpointError(f"{key}={checkpoint}: a localizer trained on floor-plan depths (data.depth_map="
                                  f"{self.trained.depth_map}) sees no furniture; train the obstacle sensor with "
                                  "python -m flona.train +experiment=obstacle_depth")
        h = self.trained.model.hparams
        self.angles, self.max_range = column_angles(int(h.num_columns), float(h.fov)), float(max_range)
        self.image_size = self.trained.image_size or 96

    def distances(self, observations: list[Observation]) -> np.ndarray:
        import torch

        from flona.data.transforms import prepare_image

        frames = np.stack([prepare_image(o.image, self.image_size, square="crop") for o in observations])
        depth = self.trained.model.predict_depths_eval(torch.from_numpy(frames)).float().cpu().numpy()
        return depth / np.cos(self.angles)[None]


class RouteMemory:
    """Bumps and sightings per episode (see the module doc) and, per episode, the route grid avoiding them."""

    def __init__(self, inputs: PolicyInputs, radius: float = 0.0, weight: float = 50.0,
                 sensor: ObstacleSensor | None = None, seen_radius: float = 0.25, seen_weight: float = 50.0,
                 wall_margin: float = 0.1):
        if radius < 0 or weight < 0 or seen_radius < 0 or seen_weight < 0:
            raise ValueError(f"evaluation.bump_radius, bump_weight and the obstacle memory's radius and weight must "
                             f"be >= 0, got {radius}, {weight}, {seen_radius}, {seen_weight}")
        self.inputs, self.radius, self.weight = inputs, float(radius), float(weight)
        self.sensor, self.seen_radius, self.seen_weight = sensor, float(seen_radius), float(seen_weight)
        self.wall_margin = float(wall_margin)
        self._near_walls: dict[str, np.ndarray] = {}  # scene -> (H, W) bool, within wall_margin of a plan wall
        self._bumps: dict[int, list[np.ndarray]] = {}
        self._marks: dict[int, np.ndarray] = {}  # episode -> (n,) penalty per route-grid cell
        self._grids: dict[int, RouteGrid] = {}

    @property
    def active(self) -> bool:
        return self.inputs.cfg.uses_route and (self.radius > 0 or self.sensor is not None)

    def route_grids(self, observations: list[Observation]) -> list[RouteGrid | None]:
        """Each observation's route grid after noting its bump and its sightings; None: the scene's own."""
        for obs in observations:
            if obs.new_episode:
                self.forget(obs.key)
        if not self.active:
            return [None] * len(observations)
        sightings = self.sensor.distances(observations) if self.sensor is not None else None
        grids = []
        for i, obs in enumerate(observations):
            base = self.inputs.route_grid(obs.scene, obs.floor_plan, obs.map_frame)
            marks = self._marks.setdefault(obs.key, np.zeros(len(base.cells)))
            new = np.zeros_like(marks)
            if self.radius > 0 and obs.turned and obs.bump_bearing is not None:
                bearing = obs.yaw + obs.bump_bearing
                bump = obs.position + self.inputs.cfg.route_radius * np.array([np.cos(bearing), np.sin(bearing)])
                self._bumps.setdefault(obs.key, []).append(bump)
                new = np.where(base.cells_near(bump[None], self.radius), self.weight, new)
            if sightings is not None:
                seen = sightings[i] < self.sensor.max_range
                rays = obs.yaw + self.sensor.angles[seen]
                points = obs.position + sightings[i][seen, None] * np.stack([np.cos(rays), np.sin(rays)], -1)
                points = points[~self._on_walls(obs, points)]
                new = np.maximum(new, np.where(base.cells_near(points, self.seen_radius), self.seen_weight, 0.0))
            if (new > marks).any() or (obs.key not in self._grids and marks.any()):
                np.maximum(marks, new, out=marks)
                self._grids[obs.key] = base.with_penalty(marks)
            grids.append(self._grids.get(obs.key))
        return grids

    def _on_walls(self, obs: Observation, points: np.ndarray) -> np.ndarray:
        """(K,) bool: ``points`` within ``wall_margin`` of a wall of the floor plan (or off the map)."""
        if obs.scene not in self._near_walls:
            free = (obs.floor_plan > 0).astype(np.uint8)
            metres = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * obs.map_frame.resolution
            self._near_walls[obs.scene] = metres < self.wall_margin
        near, frame = self._near_walls[obs.scene], obs.map_frame
        rows, cols = frame.world_to_index(points)
        inside = frame.contains(points)
        return ~inside | near[np.clip(rows, 0, frame.height - 1), np.clip(cols, 0, frame.width - 1)]

    def bumps(self, key: int) -> list[np.ndarray]:
        """(2,) world metres of each bump of episode ``key`` so far."""
        return self._bumps.get(key, [])

    def forget(self, key: int) -> None:
        for store in (self._bumps, self._marks, self._grids):
            store.pop(key, None)
