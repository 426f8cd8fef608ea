"""Expert episodes: start and goal far apart on the dilated traversability map, an A* path between
them resampled at the frame spacing, and the heading point ``heading_offset`` frames ahead (FACTS 1, 2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flona.map_frame import MapFrame
from flona.planning.grid import PlanningGrid, free_space, largest_component
from flona.planning.paths import path_length, plan_path, resample


@dataclass(frozen=True)
class EpisodeConfig:
    robot_radius: float = 0.18  # metres; the traversability map is dilated by it
    min_start_goal_distance: float = 3.0  # metres, straight line
    frame_spacing: float = 0.045  # metres between frames
    heading_offset: int = 6  # frames: r_i = p_{i+6} - p_i
    planning_cell: float = 0.05  # metres; A* grid
    smooth: bool = True  # shortcut the grid path where the straight line stays free
    max_tries: int = 200

    def __post_init__(self):
        if self.frame_spacing <= 0 or self.heading_offset < 1:
            raise ValueError("world.episodes: frame_spacing must be > 0 and heading_offset >= 1")


@dataclass
class Episode:
    positions: np.ndarray  # (T, 2) metres
    heading_points: np.ndarray  # (T, 2) metres
    length: float  # metres along the path

    @property
    def start(self) -> np.ndarray:
        return self.positions[0]

    @property
    def goal(self) -> np.ndarray:
        return self.positions[-1]

    def as_array(self) -> np.ndarray:
        """(T, 4) [x, y, hx, hy]: the official ``traj_<k>.npy``."""
        return np.concatenate([self.positions, self.heading_points], axis=1)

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


def sample_episode(rng: np.random.Generator, grid: PlanningGrid, cfg: EpisodeConfig) -> Episode:
    """One expert episode with start and goal at least ``min_start_goal_distance`` apart."""
    cells = np.argwhere(grid.free)
    if len(cells) < 2:
        raise RuntimeError("the planning grid has no free space to sample episodes from")
    for _ in range(cfg.max_tries):
        start, goal = grid.cell_centers(cells[rng.choice(len(cells), 2, replace=False)])
        if np.linalg.norm(goal - start) < cfg.min_start_goal_distance:
            continue
        path = plan_path(grid, start, goal, smooth=cfg.smooth)
        if path is None:
            continue
        positions = resample(path, cfg.frame_spacing)
        if len(positions) < 2:
            continue
        return Episode(positions, heading_points(positions, cfg.heading_offset), path_length(positions))
    raise RuntimeError(f"no start/goal pair at least min_start_goal_distance={cfg.min_start_goal_distance} m apart "
                       f"with a path between them after {cfg.max_tries} tries")
