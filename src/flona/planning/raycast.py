"""Ray casting on a floor plan: planar distance from points to the first wall along given directions, and the
directions of a camera's image columns.

Rays march in map pixels by sphere tracing over the Euclidean distance transform of the free space:
each step advances by a distance that cannot cross a wall pixel, so a ray takes a handful of steps
through open space and single-pixel steps only close to walls. All rays are processed at once
(vectorised), dropping the finished ones at every step.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from flona.map_frame import MapFrame

# A point inside pixel p lies at most sqrt(2)/2 px from p's centre, and a wall pixel's square reaches
# sqrt(2)/2 px from its centre: a step of (clearance of p's centre - sqrt(2)) px never enters a wall.
_SAFE_MARGIN = float(np.sqrt(2.0))


def free_mask(floor_plan: np.ndarray) -> np.ndarray:
    """(H, W) bool free space of a floor plan: uint8 maps are free where > 0 (0 = wall); bool maps as given."""
    fp = np.asarray(floor_plan)
    if fp.ndim != 2:
        raise ValueError(f"expected a (H, W) floor plan, got shape {fp.shape}")
    return fp.astype(bool) if fp.dtype == bool else fp > 0


class RayCaster:
    """Casts rays on one floor plan (the distance transform is computed once, at construction).

    ``floor_plan``: (H, W) uint8 (0 = wall) or bool (True = free) on ``frame``; ``max_range`` metres:
    rays that hit nothing within it, or leave the map, return ``max_range``.
    """

    def __init__(self, floor_plan: np.ndarray, frame: MapFrame, max_range: float):
        free = free_mask(floor_plan)
        if free.shape != (frame.height, frame.width):
            raise ValueError(f"floor plan shape {free.shape} does not match the map frame "
                             f"({frame.height}, {frame.width})")
        if not max_range > 0:
            raise ValueError(f"max_range must be positive, got {max_range}")
        self.frame = frame
        self.max_range = float(max_range)
        self.clearance = distance_transform_edt(free).astype(np.float32).ravel()  # px to the nearest wall

    def cast(self, origins: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Distances (N, M) float32 metres in [0, max_range] from ``origins`` (N, 2) world metres along
        world ``angles`` (M,) or (N, M) radians (math angle atan2(dy, dx) of the world frame).

        Origins on a wall return 0. Distances are accurate to about half a map pixel.
        """
        origins = np.asarray(origins, dtype=np.float64)
        angles = np.asarray(angles, dtype=np.float64)
        if origins.ndim != 2 or origins.shape[1] != 2:
            raise ValueError(f"origins must be (N, 2) metres, got shape {origins.shape}")
        if angles.ndim == 1:
            angles = np.broadcast_to(angles, (len(origins), len(angles)))
        if angles.ndim != 2 or angles.shape[0] != len(origins):
            raise ValueError(f"angles must be (M,) or (N, M) with N = {len(origins)}, got shape {angles.shape}")
        if not (np.isfinite(origins).all() and np.isfinite(angles).all()):
            raise ValueError("origins and angles must be finite (got NaN or inf)")
        n, m = angles.shape
        start = self.frame.world_to_pixel(origins)  # (N, 2) [col, row] continuous
        col0 = np.repeat(start[:, 0], m).astype(np.float32)
        row0 = np.repeat(start[:, 1], m).astype(np.float32)
        flat = angles.ravel()
        dcol, drow = np.cos(flat).astype(np.float32), np.sin(flat).astype(np.float32)  # rows grow with y
        return (self._march(col0, row0, dcol, drow) * self.frame.resolution).reshape(n, m)

    def _march(self, col0, row0, dcol, drow) -> np.ndarray:
        """Distances in pixels of rays given as flat float32 arrays (start pixel coords, unit directions)."""
        height, width = self.frame.height, self.frame.width
        max_px = np.float32(self.max_range / self.frame.resolution)
        result = np.full(col0.shape, max_px, dtype=np.float32)
        ids = np.arange(col0.size)
        t = np.zeros(col0.size, dtype=np.float32)
        while ids.size:
            c = np.floor(col0 + t * dcol).astype(np.int64)
            r = np.floor(row0 + t * drow).astype(np.int64)
            inside = (c >= 0) & (c < width) & (r >= 0) & (r < height)
            clearance = self.clearance[np.where(inside, r * width + c, 0)]
            hit = inside & (clearance == 0)
            # the wall boundary lies within the last (single-pixel) step: report half a step back
            result[ids[hit]] = np.maximum(t[hit] - 0.5, 0.0)
            t = t + np.maximum(clearance - _SAFE_MARGIN, 1.0)
            keep = inside & ~hit & (t < max_px)  # rays off the map or past the range keep max_px
            ids, t = ids[keep], t[keep]
            col0, row0, dcol, drow = col0[keep], row0[keep], dcol[keep], drow[keep]
        return result


def column_angles(num_columns: int, fov: float) -> np.ndarray:
    """(N,) float64 radians of the column centres relative to the heading, left (positive) to right.

    ``fov``: horizontal field of view in degrees.
    """
    if num_columns < 1:
        raise ValueError(f"num_columns must be positive, got {num_columns}")
    if not 0 < fov < 180:
        raise ValueError(f"fov must lie in (0, 180) degrees, got {fov}")
    half = num_columns / 2
    focal = half / np.tan(np.radians(fov) / 2)
    return np.arctan((half - np.arange(num_columns) - 0.5) / focal)
