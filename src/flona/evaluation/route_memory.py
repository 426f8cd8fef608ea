"""What an episode's robot has met that the floor plan does not show, and a route grid that goes around it.

Route-cue agents (the route follower, FloDiff with the route cue) plan on the floor plan, which shows walls
only. ``RouteMemory`` remembers, per episode, two kinds of evidence of what else is there:

- **bumps** (``radius`` > 0): after a recovery turn the observation carries ``bump_bearing``, the blocked step's
  direction (what a bumper and the turn's odometry tell a robot); the bump is placed ``route_radius`` ahead of
  the robot along it and the route grid's cells within ``radius`` of it cost ``1 + weight`` times more (with
  ``accumulate_bumps``, ``weight`` more per bump, on top of their sightings' cost);
- **sightings** (a ``sensor``): per image column, the distance to the nearest obstacle seen by the camera
  (``ObstacleSensor``: the oracle on the traversability map, or a network), placed in the world from the pose
  estimate and weighed as ``flona.data.inputs`` describes (``PolicyInputs.sightings`` and ``sighting_penalty``:
  the rule the training samples' route cues follow). The camera looks ahead, so furniture is avoided before the robot
  reaches it. The sensor reads the current frame and ``frames_between`` frames of the waypoints passed since
  the last plan (``Observation.between``, placed by odometry); a cell costs more once the sightings of
  ``min_views`` frames have covered it (1: at once; more: a sighting must be confirmed from other views,
  which a network's one-off errors on walls rarely are), counting ``pass_weight`` against each frame whose
  rays passed through the cell (the free space before what a column saw, up to the sighting radius short of
  it: an occupancy grid's negative evidence, which clears a one-off false sighting that later views see
  through; 0: sightings only).

Costs, not walls: where there is no other way the route still goes through (a wrong sighting cannot cut the
goal off). The grid is rebuilt only when a cell's cost changes.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Protocol

import numpy as np

from flona.data.inputs import PolicyInputs
from flona.evaluation.rollout import Observation
from flona.planning.raycast import RayCaster, column_angles
from flona.map_frame import MapFrame
from flona.planning.route import RouteGrid
from flona.scenes import Scene
from flona.sim.camera import CameraConfig, column_obstacle_distances


class ObstacleSensor(Protocol):
    angles: np.ndarray  # (N,) radians of the image columns from the heading, left positive

    def distances(self, observations: list[Observation]) -> np.ndarray:
        """(B, N) metres along each column's ray to the nearest obstacle (large where none)."""


class OracleObstacles:
    """The perfect sensor, for reference: rays cast on the traversability map (furniture included) from the
    observation's pose estimate, ``columns`` columns over ``fov`` degrees. It sees through nothing but also
    misses nothing, even what is below the camera's view: an upper bound of what a column-depth network gives."""

    def __init__(self, trav_maps: dict[str, tuple[np.ndarray, MapFrame]], fov: float, columns: int = 40,
                 max_range: float = 10.0):
        self.angles = column_angles(columns, fov)
        self._casters = {scene: RayCaster(trav, frame, max_range) for scene, (trav, frame) in trav_maps.items()}

    def distances(self, observations: list[Observation]) -> np.ndarray:
        return np.stack([self._casters[o.scene].cast(o.position[None], o.yaw + self.angles)[0] for o in observations])


class DepthCameraObstacles:
    """A perfect depth camera, for reference: the scene rendered in depth from the observation's pose
    estimate, per column the nearest point seen between the obstacle ``band``'s heights (metres). Unlike the
    oracle it misses what is below or above the camera's view: the ceiling of what any reading of the frames
    can give."""

    uses_images = False  # it renders its own depth view

    def __init__(self, scenes: dict[str, Scene], camera: CameraConfig, columns: int = 40,
                 band: tuple[float, float] = (0.15, 1.70), max_range: float = 10.0):
        self._worlds = {}  # scene -> SimWorld: one each, as a batch's episodes come from several scenes
        if not 0 <= band[0] < band[1]:
            raise ValueError(f"evaluation.obstacles.band must be [low, high] metres with 0 <= low < high, got {band}")
        self.scenes, self.camera, self.band, self.max_range = scenes, camera, tuple(band), float(max_range)
        self.angles = column_angles(columns, camera.fov)

    def _render(self, o: Observation) -> np.ndarray:
        from flona.sim.world import SimWorld  # pybullet only where depth is rendered

        if o.scene not in self._worlds:
            self._worlds[o.scene] = SimWorld(self.camera)
            self._worlds[o.scene].load_scene(self.scenes[o.scene])
        return self._worlds[o.scene].render_depth(*o.position, o.yaw)

    def distances(self, observations: list[Observation]) -> np.ndarray:
        return np.stack([column_obstacle_distances(self._render(o), self.camera.fov, self.camera.height, self.band,
                                                   self.angles, self.max_range) for o in observations])

    def close(self) -> None:
        """Disconnect its pybullet worlds (also when the sensor is dropped)."""
        for world in self._worlds.values():
            world.close()
        self._worlds.clear()

    __del__ = close


class NetworkObstacles:
    """A column-depth network trained on traversability depths (``+experiment=obstacle_depth``) as the sensor:
    the current frame's predicted planar depth per column (the bins' expectation, or with ``quantile`` the
    depth at that quantile of their distribution: lower is more cautious), turned into the distance along the
    column's ray. Several checkpoints make an ensemble: each column's bin distribution is the mean of theirs
    (a mixture), read out the same way. ``checkpoint``: a path, a list of paths, or loaded localizers
    (``TrainedLocalizer``)."""

    uses_images = True

    def __init__(self, checkpoint, device: str = "cpu", key: str = "checkpoint", quantile: float | None = None):
        from flona.errors import CheckpointError
        from flona.localization.checkpoint import TrainedLocalizer, load_localizer

        single = checkpoint is None or isinstance(checkpoint, (str, os.PathLike, TrainedLocalizer))
        paths = [checkpoint] if single else list(checkpoint)
        if not paths:
            raise ValueError(f"{key}: give a checkpoint path or a list of them, got none")
        self.members = [p if isinstance(p, TrainedLocalizer) else load_localizer(p, device, key) for p in paths]
        names = [str(p) if not isinstance(p, TrainedLocalizer) else "(in memory)" for p in paths]
        for name, trained in zip(names, self.members):
            if trained.depth_map != "traversability":
                raise CheckpointError(f"{key}={name}: a localizer trained on floor-plan depths (data.depth_map="
                                      f"{trained.depth_map}) sees no furniture; train the obstacle sensor with "
                                      "python -m flona.train +experiment=obstacle_depth")
        if quantile is not None and not 0 < quantile < 1:
            raise ValueError(f"evaluation.obstacles.quantile must lie in (0, 1) or be null, got {quantile}")
        first = self.members[0]
        h = first.model.hparams
        for name, trained in zip(names[1:], self.members[1:]):
            if _sensor_layout(trained) != _sensor_layout(first):
                raise CheckpointError(f"{key}: {name} reads (columns, fov, image size, bins) "
                                      f"{_sensor_layout(trained)}, {names[0]} {_sensor_layout(first)}; an "
                                      "ensemble needs them alike")
        self.fov = float(h.fov)
        self.angles = column_angles(int(h.num_columns), self.fov)
        self.image_size = first.image_size or 96
        self.quantile = quantile

    def distances(self, observations: list[Observation]) -> np.ndarray:
        return self.read_frames([o.image for o in observations])

    def read_frames(self, images: list[np.ndarray]) -> np.ndarray:
        """(B, N) metres along the columns' rays of B uint8 RGB frames."""
        import torch

        from flona.data.transforms import prepare_images

        frames = prepare_images(images, self.image_size, square="crop")
        if len(self.members) == 1:
            depth = self.members[0].model.column_depths_eval(frames, self.quantile)
        else:
            bins = self.members[0].model.bins
            probs = torch.stack([m.model.column_bins_eval(frames) for m in self.members]).mean(0)
            depth = bins.mean_of(probs) if self.quantile is None else bins.quantile_of(probs, self.quantile)
        return depth.float().cpu().numpy() / np.cos(self.angles)[None]


class PolicyObstacles:
    """A FloDiff policy's own obstacle head (``model.heads.obstacle_columns``) as the sensor: each column's
    distance along its ray read from the current frame, over the camera's ``fov`` degrees."""

    uses_images = True

    def __init__(self, policy, fov: float):
        if not policy.obstacle_columns:
            raise ValueError("evaluation.obstacles.sensor=policy: the checkpoint has no obstacle head (train with "
                             "model.heads.obstacle_columns=40)")
        self.policy, self.fov = policy, float(fov)
        self.angles = column_angles(policy.obstacle_columns, self.fov)

    def distances(self, observations: list[Observation]) -> np.ndarray:
        return self.read_frames([o.image for o in observations])

    def read_frames(self, images: list[np.ndarray]) -> np.ndarray:
        """(B, N) metres along the columns' rays of B uint8 RGB frames."""
        from flona.data.transforms import prepare_images

        frames = prepare_images(images, self.policy.image_size, square="crop")
        return self.policy.obstacle_depths(frames.to(self.policy.device)).float().cpu().numpy()


def _sensor_layout(trained) -> tuple:
    h, b = trained.model.hparams, trained.model.bins
    return (int(h.num_columns), float(h.fov), trained.image_size, len(b), b.d_min, b.d_max, b.exponent)


def waypoints_beyond_view(samples: np.ndarray, angles: np.ndarray, distances: np.ndarray,
                          margin: float) -> np.ndarray:
    """(S,) how many of each sample's waypoints ((S, H, 2) robot frame, metres, x ahead) lie in the camera's
    view (between its outer columns' ``angles``, radians) no nearer than ``margin`` metres short of what the
    nearest column saw (``distances`` (N,) metres along the rays): past the free space the frame shows."""
    samples = np.asarray(samples, float)
    bearing = np.arctan2(samples[..., 1], samples[..., 0])
    reach = np.hypot(samples[..., 0], samples[..., 1])
    column = np.abs(bearing[..., None] - angles).argmin(-1)  # (S, H)
    in_view = (bearing >= angles.min()) & (bearing <= angles.max())
    return (in_view & (reach > distances[column] - margin)).sum(-1)


def bump_position(obs: Observation, ahead: float) -> np.ndarray | None:
    """(2,) world metres of the bump ``obs`` reports, ``ahead`` metres from the robot along the blocked step's
    bearing; None when it reports none (no recovery turn, or no bearing)."""
    if not obs.turned or obs.bump_bearing is None:
        return None
    bearing = obs.yaw + obs.bump_bearing
    return obs.position + ahead * np.array([np.cos(bearing), np.sin(bearing)])


class RouteMemory:
    """Bumps and sightings per episode (see the module doc) and, per episode, the route grid avoiding them.
    Sightings are placed and weighed as the policy's inputs say (``InputConfig.seen_*``, ``route_map``), so a
    policy meets at rollout the route cue it was trained with."""

    def __init__(self, inputs: PolicyInputs, radius: float = 0.0, weight: float = 50.0,
                 sensor: ObstacleSensor | None = None, sighting_radius: float | None = None, frames_between: int = 0,
                 min_views: int = 1, pass_weight: float = 0.0, plan_margin: float | None = None,
                 accumulate_bumps: bool = False):
        if radius < 0 or weight < 0 or (sighting_radius is not None and sighting_radius < 0):
            raise ValueError("evaluation.bump_radius, evaluation.bump_weight and evaluation.obstacles.radius must be "
                             f">= 0, got {radius}, {weight}, {sighting_radius}")
        if frames_between < 0 or min_views < 1 or not pass_weight >= 0 or not (plan_margin is None or plan_margin >= 0):
            raise ValueError("evaluation.obstacles.frames_between, pass_weight and plan_margin must be >= 0 and "
                             f"evaluation.obstacles.min_views >= 1, got {frames_between}, {pass_weight}, {plan_margin}, "
                             f"{min_views}")
        self.inputs, self.radius, self.weight, self.sensor = inputs, float(radius), float(weight), sensor
        self.sighting_radius = sighting_radius  # None: the inputs' seen_radius (what a policy trained with)
        self.frames_between = int(frames_between) if sensor is not None else 0
        self.min_views, self.pass_weight = int(min_views), float(pass_weight)
        self.plan_margin = plan_margin  # None: the inputs' plan_margin (what a policy trained with)
        # True: each bump adds its weight to the cells near it, on top of what they cost already (sightings, earlier
        # bumps), so that pushing again and again into the same place makes the way round it cheaper at last
        self.accumulate_bumps = bool(accumulate_bumps)
        self._bumps: dict[int, list[np.ndarray]] = {}
        self._marks: dict[int, np.ndarray] = {}  # episode -> (n,) bumps' penalty per route-grid cell
        self._views: dict[int, np.ndarray] = {}  # episode -> (n,) frames whose sightings covered each cell
        self._passes: dict[int, np.ndarray] = {}  # episode -> (n,) frames whose rays passed through each cell
        self._costs: dict[int, np.ndarray] = {}  # episode -> (n,) the penalty its route grid was built with
        self._grids: dict[int, RouteGrid] = {}
        self._readings: dict[int, np.ndarray] = {}  # episode -> (N,) the sensor's reading of its current frame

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
        c = self.inputs.cfg
        views = [self._views_of(obs) for obs in observations]
        sightings = iter(self.sensor.distances([v for vs in views for v in vs])) if self.sensor is not None else None
        grids = []
        for obs, seen_by in zip(observations, views):
            base = self.inputs.route_grid(obs.scene, obs.floor_plan, obs.map_frame)
            marks = self._marks.setdefault(obs.key, np.zeros(len(base.cells)))
            bump = bump_position(obs, c.route_radius) if self.radius > 0 else None
            if bump is not None:
                self._bumps.setdefault(obs.key, []).append(bump)
                near = base.cells_near(bump[None], self.radius)
                marks[near] = marks[near] + self.weight if self.accumulate_bumps else self.weight
            cost = marks
            if sightings is not None:
                counts = self._views.setdefault(obs.key, np.zeros(len(base.cells), np.int32))
                passes = self._passes.setdefault(obs.key, np.zeros(len(base.cells), np.int32))
                for view in seen_by:
                    distances = next(sightings)
                    self._readings[obs.key] = distances  # the last view is the observation's own frame
                    points = self.inputs.sightings(obs.scene, obs.floor_plan, obs.map_frame,
                                                   np.array([[*view.position, view.yaw]]), self.sensor.angles,
                                                   distances[None], self.plan_margin)
                    counts += self.inputs.sighting_penalty(obs.scene, obs.floor_plan, obs.map_frame, points,
                                                           self.sighting_radius) > 0
                    if self.pass_weight > 0:
                        passes[self._passed_cells(base, view, distances)] += 1
                seen = counts - self.pass_weight * passes >= self.min_views
                sighted = np.where(seen, c.seen_weight, 0.0)
                cost = marks + sighted if self.accumulate_bumps else np.maximum(marks, sighted)
            last = self._costs.get(obs.key)
            if (cost.any() if last is None else not np.array_equal(cost, last)):
                self._costs[obs.key] = cost.copy()
                self._grids[obs.key] = base.with_penalty(cost)
            grids.append(self._grids.get(obs.key))
        return grids

    def _passed_cells(self, grid: RouteGrid, view: Observation, distances: np.ndarray) -> np.ndarray:
        """Indices of ``grid``'s cells that the rays of ``view``'s columns pass through before what they saw
        ((N,) ``distances``, metres), up to the sighting radius short of it and within ``seen_range``."""
        radius = self.inputs.cfg.seen_radius if self.sighting_radius is None else self.sighting_radius
        reach = np.minimum(np.asarray(distances, float) - radius, self.inputs.cfg.seen_range)  # (N,)
        steps = np.arange(0.0, max(float(reach.max()), 0.0), grid.grid.cell)  # (S,)
        rays = view.yaw + self.sensor.angles
        points = view.position + steps[None, :, None] * np.stack([np.cos(rays), np.sin(rays)], -1)[:, None]
        cells = grid.cell_indices(points[steps[None] < reach[:, None]])
        return np.unique(cells[cells >= 0])

    def _views_of(self, obs: Observation) -> list[Observation]:
        """The frames the sensor reads for ``obs``: the last ``frames_between`` of ``obs.between``, then its own."""
        if self.sensor is None:
            return []
        earlier = obs.between[-self.frames_between:] if self.frames_between else []
        return [*(replace(obs, position=np.asarray(pose[:2], np.float64), yaw=float(pose[2]), image=frame)
                  for pose, frame in earlier), obs]

    def reading(self, key: int) -> np.ndarray | None:
        """(N,) metres along ``sensor.angles``: the sensor's distances in episode ``key``'s current frame (None
        before its first plan or without a sensor)."""
        return self._readings.get(key)

    def bumps(self, key: int) -> list[np.ndarray]:
        """(2,) world metres of each bump of episode ``key`` so far."""
        return self._bumps.get(key, [])

    def forget(self, key: int) -> None:
        for store in (self._bumps, self._marks, self._views, self._passes, self._costs, self._grids,
                      self._readings):
            store.pop(key, None)
