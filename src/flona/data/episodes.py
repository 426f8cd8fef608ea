"""Expert episodes: start and goal far apart on the dilated traversability map, an A* path between
them resampled at the frame spacing, and the heading point ``heading_offset`` frames ahead (FACTS 1, 2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flona.map_frame import MapFrame
from flona.planning.grid import PlanningGrid, free_space, largest_component
from flona.planning.paths import geodesic_length, path_length, plan_path, resample
from flona.planning.route import RouteGrid


@dataclass(frozen=True)
class EpisodeConfig:
    robot_radius: float = 0.18  # metres; the traversability map is dilated by it
    min_start_goal_distance: float = 3.0  # metres, straight line
    frame_spacing: float = 0.045  # metres between frames
    heading_offset: int = 6  # frames: r_i = p_{i+6} - p_i
    planning_cell: float = 0.05  # metres; A* grid
    smooth: bool = True  # shortcut the grid path where the straight line stays free
    max_tries: int = 200
    clearance: float = 0.0  # metres beyond the radius that paths keep from obstacles where there is room (0: paper)
    clearance_weight: float = 4.0  # extra cost per metre of a cell with no spare clearance at all
    recovery_per_episode: int = 0  # off-path episodes per training episode (0: paper)
    recovery_offset: float = 0.3  # metres: lateral displacement from the expert path, up to
    recovery_yaw: float = 90.0  # degrees: heading turned away from the path, up to
    recovery_frames: int = 48  # frames of an off-path episode (its start and the way back to the route)
    route_recovery_per_episode: int = 0  # off-path episodes per training episode on the floor-plan route (0: paper)
    route_recovery_look: float = 0.6  # metres: their start lies this close before furniture blocks the route

    def __post_init__(self):
        if self.frame_spacing <= 0 or self.heading_offset < 1:
            raise ValueError("world.episodes: frame_spacing must be > 0 and heading_offset >= 1")
        if self.clearance < 0 or self.clearance_weight < 0:
            raise ValueError(f"world.episodes.clearance and clearance_weight must be >= 0, "
                             f"got {self.clearance}, {self.clearance_weight}")
        if self.recovery_per_episode < 0 or self.recovery_offset < 0 or not 0 <= self.recovery_yaw <= 180:
            raise ValueError("world.episodes: recovery_per_episode >= 0, recovery_offset >= 0 and "
                             f"recovery_yaw in [0, 180] required, got {self.recovery_per_episode}, "
                             f"{self.recovery_offset}, {self.recovery_yaw}")
        if self.recovery_frames < 2:
            raise ValueError(f"world.episodes.recovery_frames must be >= 2, got {self.recovery_frames}")
        if self.route_recovery_per_episode < 0 or self.route_recovery_look <= 0:
            raise ValueError(f"world.episodes: route_recovery_per_episode >= 0 and route_recovery_look > 0 required, "
                             f"got {self.route_recovery_per_episode}, {self.route_recovery_look}")


@dataclass
class Episode:
    positions: np.ndarray  # (T, 2) metres
    heading_points: np.ndarray  # (T, 2) metres
    length: float  # metres along the path
    start_yaw: float | None = None  # radians; None: along the path (off-path episodes start turned away)

    @property
    def start(self) -> np.ndarray:
        return self.positions[0]

    @property
    def goal(self) -> np.ndarray:
        return self.positions[-1]

    def as_array(self) -> np.ndarray:
        """(T, 4) [x, y, hx, hy]: the official ``traj_<k>.npy`` (a turned start looks at its own heading)."""
        traj = np.concatenate([self.positions, self.heading_points], axis=1)
        if self.start_yaw is not None:
            reach = max(float(np.linalg.norm(traj[0, 2:] - traj[0, :2])), 1e-3)
            traj[0, 2:] = traj[0, :2] + reach * np.array([np.cos(self.start_yaw), np.sin(self.start_yaw)])
        return traj

    @property
    def yaws(self) -> np.ndarray:
        return trajectory_yaws(self.as_array())


def heading_points(positions: np.ndarray, offset: int) -> np.ndarray:
    """(T, 2) points ``offset`` frames ahead; past the end the last step is continued, so yaw stays defined."""
    T = len(positions)
    if T < 2:
        raise ValueError("an episode needs at least two positions to define a heading")
    ahead = np.empty_like(positions)
    inside = max(T - offset, 0)
    ahead[:inside] = positions[offset:offset + inside]
    beyond = np.arange(inside, T) + offset - (T - 1)  # frames past the last one
    ahead[inside:] = positions[-1] + beyond[:, None] * (positions[-1] - positions[-2])
    return ahead


def trajectory_yaws(traj: np.ndarray) -> np.ndarray:
    """(T,) yaw in radians of a (T, 4) [x, y, hx, hy] trajectory: atan2 of (heading point - position)."""
    return np.arctan2(traj[:, 3] - traj[:, 1], traj[:, 2] - traj[:, 0])


def planning_grid(trav_map: np.ndarray, frame: MapFrame, cfg: EpisodeConfig) -> PlanningGrid:
    """A* grid over the largest connected part of the traversability map dilated by the robot radius."""
    free = largest_component(free_space(trav_map, cfg.robot_radius, frame.resolution))
    return PlanningGrid.from_free_space(free, frame, cfg.planning_cell)


class ExpertPlanner:
    """Expert paths on the traversability map: A* on the dilated map (``clearance`` 0, the paper) or
    routes that keep ``clearance`` from obstacles where the passage allows (``RouteGrid``)."""

    def __init__(self, trav_map: np.ndarray, frame: MapFrame, cfg: EpisodeConfig):
        self.cfg, self.grid = cfg, planning_grid(trav_map, frame, cfg)
        self.routes = (RouteGrid(np.where(self.grid.fine, trav_map, 0).astype(np.uint8), frame, 0.0,
                                 cfg.planning_cell, cfg.clearance, cfg.clearance_weight)
                       if cfg.clearance > 0 else None)

    def geodesic_length(self, start: np.ndarray, goal: np.ndarray) -> float:
        """Metres of the shortest path on the traversability map dilated by the robot radius (SPL's l),
        whatever ``clearance`` the expert keeps."""
        return geodesic_length(self.grid, start, goal)

    def path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        if self.routes is None:
            return plan_path(self.grid, start, goal, smooth=self.cfg.smooth)
        return self.routes.route(start, goal, smooth=self.cfg.smooth, join=False)

    def episode(self, start: np.ndarray, goal: np.ndarray, start_yaw: float | None = None) -> Episode | None:
        path = self.path(start, goal)
        if path is None:
            return None
        positions = resample(path, self.cfg.frame_spacing)
        if len(positions) < 2:
            return None
        return Episode(positions, heading_points(positions, self.cfg.heading_offset), path_length(positions),
                       start_yaw)


def sample_episode(rng: np.random.Generator, planner: ExpertPlanner) -> Episode:
    """One expert episode with start and goal at least ``min_start_goal_distance`` apart."""
    grid, cfg = planner.grid, planner.cfg
    cells = np.argwhere(grid.free)
    if len(cells) < 2:
        raise RuntimeError("the planning grid has no free space to sample episodes from")
    for _ in range(cfg.max_tries):
        start, goal = grid.cell_centers(cells[rng.choice(len(cells), 2, replace=False)])
        if np.linalg.norm(goal - start) < cfg.min_start_goal_distance:
            continue
        episode = planner.episode(start, goal)
        if episode is not None:
            return episode
    raise RuntimeError(f"no start/goal pair at least min_start_goal_distance={cfg.min_start_goal_distance} m apart "
                       f"with a path between them after {cfg.max_tries} tries")


def _recovery_from(planner: ExpertPlanner, expert: Episode, start: np.ndarray,
                   yaw: float) -> tuple[Episode, int] | None:
    """The expert's way from (start, yaw) to ``expert``'s goal cut to ``recovery_frames`` frames, and the
    number of frames of the whole way; None without one."""
    cfg = planner.cfg
    episode = planner.episode(start, expert.goal, start_yaw=yaw)
    if episode is None:
        return None
    n = min(cfg.recovery_frames, len(episode.positions))
    if n < 2:
        return None
    return Episode(episode.positions[:n], episode.heading_points[:n], path_length(episode.positions[:n]), yaw), \
        len(episode.positions)


def sample_recovery(rng: np.random.Generator, planner: ExpertPlanner, expert: Episode) -> tuple[Episode, int] | None:
    """An off-path episode: a pose beside ``expert``'s path (up to ``recovery_offset`` metres sideways,
    the heading turned up to ``recovery_yaw`` degrees away from the path) and the expert's way from there
    to the episode's goal, cut to ``recovery_frames`` frames (a prefix of a shortest path is one too),
    and the number of frames of the whole way. None when no displaced pose in free space was found."""
    cfg, T = planner.cfg, len(expert.positions)
    yaws = expert.yaws
    for _ in range(20):
        i = int(rng.integers(0, max(1, T - cfg.heading_offset)))
        normal = np.array([-np.sin(yaws[i]), np.cos(yaws[i])])
        start = expert.positions[i] + rng.uniform(-cfg.recovery_offset, cfg.recovery_offset) * normal
        if not planner.grid.is_free(start):
            continue
        yaw = float(yaws[i] + np.radians(rng.uniform(-cfg.recovery_yaw, cfg.recovery_yaw)))
        if (drawn := _recovery_from(planner, expert, start, yaw)) is not None:
            return drawn
    return None


def sample_route_recovery(rng: np.random.Generator, planner: ExpertPlanner, expert: Episode,
                          floor_routes: RouteGrid) -> tuple[Episode, int] | None:
    """An off-path episode where a driver that follows the floor plan goes: a pose on the floor-plan
    route (``floor_routes``, walls only) of ``expert``'s start and goal, at most ``route_recovery_look``
    metres before furniture blocks that route (anywhere on it when nothing does), heading along it up
    to ``recovery_yaw`` / 2 degrees off; then the expert's way from there (``sample_recovery``)."""
    cfg = planner.cfg
    route = floor_routes.route(expert.start, expert.goal)
    if route is None:
        return None
    points = resample(route, cfg.frame_spacing)
    if len(points) <= cfg.heading_offset:
        return None
    free = planner.grid.is_free(points)
    look = max(1, int(round(cfg.route_recovery_look / cfg.frame_spacing)))
    # free points followed within `look` frames by a blocked one: a route follower is about to bump
    blocked_ahead = np.array([not free[i + 1:i + 1 + look].all() for i in range(len(points))])
    candidates = np.flatnonzero(free & blocked_ahead)
    if len(candidates) == 0:
        candidates = np.flatnonzero(free)
    if len(candidates) == 0:
        return None
    for _ in range(5):
        i = int(rng.choice(candidates))
        ahead = points[min(i + cfg.heading_offset, len(points) - 1)] - points[i]
        yaw = float(np.arctan2(ahead[1], ahead[0]) + np.radians(rng.uniform(-0.5, 0.5) * cfg.recovery_yaw))
        if (drawn := _recovery_from(planner, expert, points[i], yaw)) is not None:
            return drawn
    return None
