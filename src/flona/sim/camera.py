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
