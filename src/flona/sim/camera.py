"""The agent's pinhole camera: fixed height, level, looking along the heading."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraConfig:
    height: float = 0.85  # metres above the floor
    fov: float = 45.0  # vertical field of view, degrees (the paper's; the authors' code uses 90)
    resolution: int = 128  # square images, pixels per side
    near: float = 0.05  # metres
    far: float = 30.0  # metres

    def __post_init__(self):
        if not 1.0 <= self.fov < 180.0:
            raise ValueError(f"camera.fov must lie in [1, 180) degrees, got {self.fov}")
        if self.resolution < 8:
            raise ValueError(f"camera.resolution must be at least 8 pixels, got {self.resolution}")


def view_target(x: float, y: float, yaw: float, height: float) -> tuple[list[float], list[float]]:
    """Eye and look-at points (metres) of a level camera at (x, y) facing ``yaw`` radians."""
    eye = [float(x), float(y), float(height)]
    return eye, [eye[0] + float(np.cos(yaw)), eye[1] + float(np.sin(yaw)), eye[2]]


def column_obstacle_distances(depth: np.ndarray, fov: float, height: float, band: tuple[float, float],
                              angles: np.ndarray, max_range: float) -> np.ndarray:
    """(N,) metres along each of the ``angles`` (radians from the heading, left positive) to the nearest
    point the camera sees between heights ``band`` (metres above the floor): what a perfect depth camera
    tells of obstacles, nothing below or above its view; ``max_range`` where a column sees none.
    ``depth``: (R, R) planar depth (metres along the optical axis) of a level camera ``height`` metres up
    with a square ``fov`` degrees view (``SimWorld.render_depth``)."""
    r = depth.shape[0]
    t = np.tan(np.radians(fov) / 2)
    across = (np.arange(r) + 0.5 - r / 2) / (r / 2) * t  # (R,) right of the axis per metre ahead, per image column
    up = (r / 2 - np.arange(r) - 0.5) / (r / 2) * t  # (R,) up per metre ahead, per image row
    z = height + up[:, None] * depth  # (R, R) metres above the floor
    seen = np.where((z >= band[0]) & (z <= band[1]), depth, np.inf).min(0) * np.sqrt(1 + across ** 2)  # (R,)
    cols = np.clip(np.round(r / 2 - 0.5 - np.tan(angles) / t * (r / 2)).astype(int), 0, r - 1)
    return np.minimum(seen[cols], max_range)
