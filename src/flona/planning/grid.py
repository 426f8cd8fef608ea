"""Occupancy grids for planning: free space shrunk by the robot radius, coarse planning grids,
line-of-sight checks. Maps are (H, W) uint8 with 0 = obstacle (the FloNa convention)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from flona.map_frame import MapFrame


def free_space(occupancy_map: np.ndarray, radius: float, resolution: float) -> np.ndarray:
    """(H, W) bool: pixels at least ``radius`` metres from every obstacle pixel (map value 0)."""
    if occupancy_map.ndim != 2:
        raise ValueError(f"expected a (H, W) map, got shape {occupancy_map.shape}")
    free = (occupancy_map > 0).astype(np.uint8)
    dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist * resolution > radius


def largest_component(free: np.ndarray) -> np.ndarray:
    """The largest 8-connected region of a bool grid."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(free, dtype=bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


@dataclass
class PlanningGrid:
    """A coarse grid over a fine free-space mask: a coarse cell is free only if all its pixels are.

    ``free`` is (H // factor, W // factor) bool; ``fine`` the full-resolution mask it came from.
    """

    fine: np.ndarray
    frame: MapFrame
    factor: int
    free: np.ndarray

    @classmethod
    def from_free_space(cls, fine: np.ndarray, frame: MapFrame, cell: float) -> "PlanningGrid":
        factor = max(1, int(round(cell / frame.resolution)))
        h, w = fine.shape[0] // factor, fine.shape[1] // factor
        blocks = fine[: h * factor, : w * factor].reshape(h, factor, w, factor)
        return cls(fine, frame, factor, blocks.all(axis=(1, 3)))

    @property
    def cell(self) -> float:
        return self.factor * self.frame.resolution

    def to_cell(self, xy: np.ndarray) -> tuple[int, int]:
        rows, cols = self.frame.world_to_index(np.asarray(xy))
        return int(rows) // self.factor, int(cols) // self.factor

    def cell_centers(self, cells: np.ndarray) -> np.ndarray:
        """(N, 2) int [row, col] coarse cells -> (N, 2) metres."""
        cells = np.asarray(cells)
        centre = (cells + 0.5) * self.factor
        return self.frame.pixel_to_world(centre[:, ::-1])

    def cell_is_free(self, xy: np.ndarray) -> bool:
        """Whether the coarse cell of ``xy`` (metres) is on the grid and free (A* can start there)."""
        r, c = self.to_cell(xy)
        return 0 <= r < self.free.shape[0] and 0 <= c < self.free.shape[1] and bool(self.free[r, c])

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) metres -> (...) bool on the fine mask (False off the map)."""
        xy = np.asarray(xy)
        inside = self.frame.contains(xy)
        rows, cols = self.frame.world_to_index(xy)
        rows, cols = np.clip(rows, 0, self.fine.shape[0] - 1), np.clip(cols, 0, self.fine.shape[1] - 1)
        return inside & self.fine[rows, cols]

    def line_is_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the segment a -> b (metres) stays on free fine pixels."""
        return bool(self.lines_are_free(a, np.asarray(b, float)[None])[0])

    def lines_are_free(self, a: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(K,) bool: whether each segment from ``a`` ((2,) metres) to a row of ``ends`` ((K, 2) metres) stays
        on free fine pixels, sampled every half pixel (``np.linspace``'s points, in one pass for all K)."""
        a, ends = np.asarray(a, float), np.asarray(ends, float).reshape(-1, 2)
        counts = np.ceil(np.linalg.norm(ends - a, axis=1) / (0.5 * self.frame.resolution)).astype(np.int64) + 1
        offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
        k = np.arange(counts.sum()) - np.repeat(offsets, counts)
        step = np.repeat(1.0 / np.maximum(counts - 1, 1), counts)
        t = k * step
        t[(offsets + counts - 1)[counts > 1]] = 1.0  # linspace ends exactly at 1
        t = t[:, None]
        free = self.is_free(a * (1 - t) + np.repeat(ends, counts, axis=0) * t)
        return np.logical_and.reduceat(free, offsets)


class GridRegions:
    """The connected regions of a ``PlanningGrid``'s free cells, and the free cell of a region nearest to any
    point (a look-up table per region, built when first asked for).

    ``labels``: (h, w) int on the coarse grid, 0 off the free space and 1, 2, ... per region, connected as the
    caller's planner connects cells."""

    def __init__(self, grid: PlanningGrid, labels: np.ndarray):
        if labels.shape != grid.free.shape:
            raise ValueError(f"labels must have the grid's shape {grid.free.shape}, got {labels.shape}")
        self.grid, self.labels = grid, labels
        self._nearest: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def cell(self, xy: np.ndarray) -> tuple[int, int]:
        """The coarse cell of ``xy`` (metres), clipped to the grid."""
        rows, cols = self.grid.frame.world_to_index(np.asarray(xy, float))
        h, w = self.grid.free.shape
        return int(np.clip(rows // self.grid.factor, 0, h - 1)), int(np.clip(cols // self.grid.factor, 0, w - 1))

    def nearest(self, xy: np.ndarray, label: int = 0) -> tuple[int, int]:
        """The free cell of region ``label`` (0: any region) nearest to ``xy`` (metres)."""
        if label not in self._nearest:
            mask = self.labels == label if label else self.grid.free
            if not mask.any():
                raise ValueError("the planning grid has no free cell (the map is all obstacle at this robot radius)")
            _, (rows, cols) = ndimage.distance_transform_edt(~mask, return_indices=True)
            self._nearest[label] = (rows, cols)
        r, c = self.cell(xy)
        rows, cols = self._nearest[label]
        return int(rows[r, c]), int(cols[r, c])
