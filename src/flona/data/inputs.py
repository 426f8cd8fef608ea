"""The policy's inputs from what a robot has: frames, a pose, a goal and the floor plan.

One builder serves the training samples (``data.segments``) and the rollout agent
(``evaluation.agents``), so what the policy sees in training and in closed loop cannot drift apart.
Its settings travel in the checkpoint (``model.inputs``). Keys it returns (before collation):

  obs_images (C+1, 3, S, S) normalised frames, oldest first (a short history repeats its oldest frame)
  floor_plan (3, S, S) the whole plan padded square; position (2,) m; yaw () rad;
  heading_point (2,) m; goal (2,) m                                  -- the paper's condition
  goal_vector (3,): goal in the robot frame, [x, y] / max(distance, 1 m) and tanh(distance / 5 m)
  route (R, 2): robot-frame points every ``route_spacing`` m along the A* route on the floor plan from
                the pose to the goal, held at the goal, divided by R * route_spacing   -- ``relative`` only
  plan_rays (P,): metres to the floor plan's walls along P rays evenly round the robot, the first straight
                ahead, counter-clockwise, divided by ``plan_ray_range`` (their cap)  -- ``relative``, P > 0 only

The route is planned on the floor plan (``route_map=floor_plan``) or on nothing but what the camera saw
(``route_map=seen``: the floor plan masked, as Loc-Diff; free wherever nothing was seen), and goes around
**sightings**: obstacles the camera saw on the way, points where a column's ray met something nearer than
``seen_range`` and, on the floor plan, more than ``plan_margin`` nearer than the plan's own wall along that
ray (what the plan shows is no news, and a wall seen a little short would narrow its doors); route cells within
``seen_radius`` of a sighting cost ``1 + seen_weight`` times more. At rollout the sightings come from an
obstacle sensor (``evaluation.route_memory``); in training (``seen_every`` > 0) from the traversability map seen
from the episode's past frames, every ``seen_every``-th back from the sample's (what a perfect sensor would have
reported at the rollout's re-plans), as the ground-truth pose stands in for a localizer's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flona.data.transforms import prepare_image
from flona.map_frame import MapFrame
from flona.planning.raycast import RayCaster, column_angles
from flona.planning.route import RouteGrid, route_ahead

CONDITIONS = ("absolute", "relative")
ROUTE_MAPS = ("floor_plan", "seen")


def sighting_mask(distances: np.ndarray, walls: np.ndarray | None, seen_range: float,
                  plan_margin: float) -> np.ndarray:
    """Bool, the shape of ``distances`` (metres along rays): the rays that give a sighting, nearer than
    ``seen_range`` and, given the floor plan's ``walls`` along the same rays, ``plan_margin`` short of them."""
    keep = distances < seen_range
    return keep if walls is None else keep & (distances < walls - plan_margin)


@dataclass(frozen=True)
class InputConfig:
    condition: str = "absolute"  # absolute (paper: world pose and goal) | relative (robot-frame goal + route)
    route_points: int = 8  # relative: floor-plan route points ahead (0: no route cue)
    route_spacing: float = 0.25  # metres between route points
    route_radius: float = 0.18  # metres: the floor plan is shrunk by the robot radius for the route
    route_clearance: float = 0.1  # metres beyond the radius the route keeps from walls where there is room
    route_cell: float = 0.05  # metres: the route's grid cell
    look_ahead: float = 0.27  # metres: the heading point ahead of the pose (the data's 6 frames of 0.045 m)
    route_map: str = "floor_plan"  # what the route is planned on: floor_plan | seen (sightings alone)
    seen_every: int = 0  # training: sightings from every seen_every-th past frame shape the cue (0: none)
    seen_columns: int = 40  # training: image columns with a sighting each
    seen_range: float = 3.0  # metres: a column's ray meeting something nearer is a sighting
    seen_radius: float = 0.25  # metres: route cells this close to a sighting cost more ...
    seen_weight: float = 50.0  # ... 1 + this many times
    plan_margin: float = 0.3  # metres: on the floor plan, a sighting must be this much nearer than its wall
    plan_rays: int = 0  # relative: the walls round the robot, rays cast on the floor plan (0: none)
    plan_ray_range: float = 2.0  # metres: the rays' cap

    def __post_init__(self):
        if self.condition not in CONDITIONS:
            raise ValueError(f"model.inputs.condition must be one of {CONDITIONS}, got {self.condition!r}")
        if self.route_points < 0 or self.route_spacing <= 0 or self.route_cell <= 0:
            raise ValueError(f"model.inputs: route_points >= 0, route_spacing > 0 and route_cell > 0 required, got "
                             f"{self.route_points}, {self.route_spacing}, {self.route_cell}")
        if self.route_radius < 0 or self.route_clearance < 0 or self.look_ahead <= 0:
            raise ValueError(f"model.inputs: route_radius >= 0, route_clearance >= 0 and look_ahead > 0 required, "
                             f"got {self.route_radius}, {self.route_clearance}, {self.look_ahead}")
        if self.plan_rays < 0 or self.plan_ray_range <= 0:
            raise ValueError(f"model.inputs: plan_rays >= 0 and plan_ray_range > 0 required, got {self.plan_rays}, "
                             f"{self.plan_ray_range}")
        if self.route_map not in ROUTE_MAPS:
            raise ValueError(f"model.inputs.route_map must be one of {ROUTE_MAPS}, got {self.route_map!r}")
        if (self.seen_every < 0 or self.seen_columns < 1 or self.seen_range <= 0 or self.seen_radius < 0
                or self.seen_weight < 0 or self.plan_margin < 0):
            raise ValueError("model.inputs: seen_every >= 0, seen_columns >= 1, seen_range > 0 and seen_radius, "
                             f"seen_weight, plan_margin >= 0 required, got {self.seen_every}, {self.seen_columns}, "
                             f"{self.seen_range}, {self.seen_radius}, {self.seen_weight}, {self.plan_margin}")

    @property
    def uses_route(self) -> bool:
        return self.condition == "relative" and self.route_points > 0


def to_robot_frame(points: np.ndarray, position: np.ndarray, yaw: float) -> np.ndarray:
    """(..., 2) world metres -> robot frame at (position, yaw): R(-yaw) (p - position), x ahead."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points, np.float64) - position
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def goal_vector(position: np.ndarray, yaw: float, goal: np.ndarray) -> np.ndarray:
    """(3,) float32: the goal in the robot frame, scaled to about 1 (see the module docstring)."""
    g = to_robot_frame(goal, position, yaw)
    d = float(np.hypot(*g))
    return np.array([g[0] / max(d, 1.0), g[1] / max(d, 1.0), math.tanh(d / 5.0)], np.float32)


class PolicyInputs:
    """Builds the inputs of one observation; floor plans and their route grids are kept per scene."""

    def __init__(self, cfg: InputConfig, image_size: int):
        self.cfg, self.image_size = cfg, image_size
        self._plans: dict[str, np.ndarray] = {}
        self._routes: dict[str, RouteGrid] = {}
        self._casters: dict[tuple[str, str, float], RayCaster] = {}  # (scene, floor_plan | obstacles, reach)

    def frame(self, image: np.ndarray) -> np.ndarray:
        """(R, R, 3) uint8 camera frame -> (3, S, S) float32 (centre crop, resize, ImageNet normalisation)."""
        return prepare_image(image, self.image_size, square="crop")

    def floor_plan(self, scene: str, plan: np.ndarray) -> np.ndarray:
        if scene not in self._plans:
            self._plans[scene] = prepare_image(plan, self.image_size, square="pad")
        return self._plans[scene]

    def route_grid(self, scene: str, plan: np.ndarray, frame: MapFrame) -> RouteGrid:
        """The scene's route grid before any sighting: on its floor plan, or on an empty map (``route_map=seen``)."""
        if scene not in self._routes:
            c = self.cfg
            walls = plan if c.route_map == "floor_plan" else np.full_like(plan, 255)
            self._routes[scene] = RouteGrid(walls, frame, c.route_radius, c.route_cell, c.route_clearance)
        return self._routes[scene]

    def _caster(self, scene: str, what: str, occupancy: np.ndarray, frame: MapFrame, reach: float) -> RayCaster:
        """The scene's caster on ``what`` (floor_plan | obstacles), rays out to ``reach`` metres."""
        if (scene, what, reach) not in self._casters:
            self._casters[(scene, what, reach)] = RayCaster(occupancy, frame, reach)
        return self._casters[(scene, what, reach)]

    def sightings(self, scene: str, plan: np.ndarray, frame: MapFrame, poses: np.ndarray, angles: np.ndarray,
                  distances: np.ndarray, plan_margin: float | None = None) -> np.ndarray:
        """(K, 2) world metres of the sightings (see the module doc) of (P, N) ``distances`` (metres along the
        rays of (N,) column ``angles`` from the heading) seen from (P, 3) ``poses`` [x, y, yaw]; ``plan_margin``
        (metres; None: the config's) how much nearer than the floor plan's wall a sighting must be."""
        c = self.cfg
        margin = c.plan_margin if plan_margin is None else float(plan_margin)
        poses, d = np.asarray(poses, np.float64).reshape(-1, 3), np.asarray(distances, np.float64)
        rays = poses[:, 2:3] + np.asarray(angles, np.float64)[None]
        walls = self._caster(scene, "floor_plan", plan, frame, c.seen_range + margin).cast(poses[:, :2], rays) \
            if c.route_map == "floor_plan" else None
        keep = sighting_mask(d, walls, c.seen_range, margin)
        points = poses[:, None, :2] + d[..., None] * np.stack([np.cos(rays), np.sin(rays)], -1)
        return points[keep]

    def obstacle_depths(self, scene: str, obstacles: np.ndarray, frame: MapFrame, poses: np.ndarray, columns: int,
                        fov: float) -> np.ndarray:
        """(P, columns) metres (or (columns,) for one (3,) pose) a perfect sensor reads from (P, 3)
        ``poses`` [x, y, yaw]: the rays of ``columns`` columns over ``fov`` degrees cast on ``obstacles`` (the
        traversability map), capped at ``seen_range`` + ``plan_margin``."""
        angles = column_angles(columns, fov)
        p = np.asarray(poses, np.float64).reshape(-1, 3)
        reach = self.cfg.seen_range + self.cfg.plan_margin
        depths = self._caster(scene, "obstacles", obstacles, frame, reach).cast(p[:, :2], p[:, 2:3] + angles[None])
        return depths.reshape(np.shape(poses)[:-1] + (columns,))

    def seen_from(self, scene: str, plan: np.ndarray, obstacles: np.ndarray, frame: MapFrame, poses: np.ndarray,
                  fov: float) -> np.ndarray:
        """(K, 2) sightings a perfect sensor reports from (P, 3) ``poses`` [x, y, yaw]: the rays of
        ``seen_columns`` columns over ``fov`` degrees cast on ``obstacles`` (the traversability map)."""
        poses = np.asarray(poses, np.float64).reshape(-1, 3)
        distances = self.obstacle_depths(scene, obstacles, frame, poses, self.cfg.seen_columns, fov)
        return self.sightings(scene, plan, frame, poses, column_angles(self.cfg.seen_columns, fov), distances)

    def sighting_penalty(self, scene: str, plan: np.ndarray, frame: MapFrame, points: np.ndarray,
                         radius: float | None = None) -> np.ndarray:
        """(n,) extra cost of the scene's route-grid cells within ``radius`` metres (None: ``seen_radius``) of
        sightings ((K, 2) metres)."""
        grid = self.route_grid(scene, plan, frame)
        radius = self.cfg.seen_radius if radius is None else radius
        return np.where(grid.cells_near(points, radius), self.cfg.seen_weight, 0.0)

    def route(self, scene: str, plan: np.ndarray, frame: MapFrame, position: np.ndarray, yaw: float,
              goal: np.ndarray, grid: RouteGrid | None = None) -> np.ndarray:
        """(R, 2) float32 robot-frame route cue (see the module docstring), on ``grid`` if given (the
        scene's ``route_grid`` avoiding what an agent met on the way) else on the scene's ``route_grid``."""
        c = self.cfg
        grid = self.route_grid(scene, plan, frame) if grid is None else grid
        path = grid.route(position, goal, smooth=False)
        ahead = route_ahead(path, c.route_points, c.route_spacing)
        return (to_robot_frame(ahead, position, yaw) / (c.route_points * c.route_spacing)).astype(np.float32)

    def plan_rays(self, scene: str, plan: np.ndarray, frame: MapFrame, position: np.ndarray,
                  yaw: float) -> np.ndarray:
        """(P,) float32 ``plan_rays`` (see the module docstring): the floor plan's walls round the pose."""
        c = self.cfg
        angles = yaw + 2 * np.pi * np.arange(c.plan_rays) / c.plan_rays
        caster = self._caster(scene, "floor_plan", plan, frame, c.plan_ray_range)
        return (caster.cast(np.asarray(position, np.float64)[None], angles)[0] / c.plan_ray_range).astype(np.float32)

    def __call__(self, scene: str, plan: np.ndarray, frame: MapFrame, frames: np.ndarray, position: np.ndarray,
                 yaw: float, goal: np.ndarray, heading_point: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The input keys for ``frames`` ((C+1, 3, S, S), prepared with ``frame``) at pose (position, yaw)
        with ``goal`` (metres) on ``plan`` ((H, W) uint8, 0 = wall, in ``frame``). ``heading_point``: the
        data's look-at point where it has one (the paper's condition), else ``look_ahead`` along the yaw."""
        return {"obs_images": frames, **self.without_frames(scene, plan, frame, position, yaw, goal, heading_point)}

    def without_frames(self, scene: str, plan: np.ndarray, frame: MapFrame, position: np.ndarray, yaw: float,
                       goal: np.ndarray, heading_point: np.ndarray | None = None,
                       route_grid: RouteGrid | None = None) -> dict[str, np.ndarray]:
        """Every input key but ``obs_images`` (arguments as ``__call__``; ``route_grid`` as ``route``'s ``grid``)."""
        position, goal = np.asarray(position, np.float64), np.asarray(goal, np.float64)
        if heading_point is None:
            heading_point = position + self.cfg.look_ahead * np.array([math.cos(yaw), math.sin(yaw)])
        out = {"floor_plan": self.floor_plan(scene, plan),
               "position": position.astype(np.float32), "yaw": np.float32(yaw),
               "heading_point": np.asarray(heading_point, np.float32), "goal": goal.astype(np.float32)}
        if self.cfg.condition == "relative":
            out["goal_vector"] = goal_vector(position, yaw, goal)
            if self.cfg.uses_route:
                out["route"] = self.route(scene, plan, frame, position, yaw, goal, route_grid)
            if self.cfg.plan_rays:
                out["plan_rays"] = self.plan_rays(scene, plan, frame, position, yaw)
        return out
