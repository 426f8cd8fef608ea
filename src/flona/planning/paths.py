"""Paths as (N, 2) polylines in metres: planning on a grid, shortcuts, resampling, lengths."""

from __future__ import annotations

import math

import cv2
import numpy as np

from flona.planning.astar import astar
from flona.planning.grid import PlanningGrid


def path_length(points: np.ndarray) -> float:
    """Length in metres of a (N, 2) polyline."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def shortcut(grid: PlanningGrid, points: np.ndarray, block: int = 32) -> np.ndarray:
    """Drop waypoints while the straight segment between the kept ones stays free (string pulling): from
    each kept point, the farthest later point it sees (the next point when it sees none further). The
    candidates are checked ``block`` at a time from the far end, in one vectorised pass each."""
    kept, i, last = [points[0]], 0, len(points) - 1
    while i < last:
        j, hi = i + 1, last
        while hi >= i + 2:
            candidates = np.arange(max(i + 2, hi - block + 1), hi + 1)
            seen = candidates[grid.lines_are_free(points[i], points[candidates])]
            if len(seen):
                j = int(seen.max())
                break
            hi = int(candidates[0]) - 1
        kept.append(points[j])
        i = j
    return np.array(kept)


def resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres along a (N, 2) polyline, ending exactly at its last point."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    points, arc = points[keep], np.concatenate([[0.0], np.cumsum(seg[seg > 1e-9])])
    if len(points) == 1:
        return points.copy()
    s = np.arange(0.0, arc[-1], spacing)
    if arc[-1] - s[-1] > 1e-9:
        s = np.append(s, arc[-1])
    return np.stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])], -1)


def plan_path(grid: PlanningGrid, start: np.ndarray, goal: np.ndarray, smooth: bool = True) -> np.ndarray | None:
    """Shortest path (metres, (N, 2), from ``start`` to ``goal`` exactly) on the grid, or None (also when an
    end lies in no free cell: a point free on the fine mask can fall in a coarse cell that is not)."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if not (grid.cell_is_free(start) and grid.cell_is_free(goal)):
        return None
    cells = astar(grid.free, grid.to_cell(start), grid.to_cell(goal))
    if cells is None:
        return None
    points = np.concatenate([start[None], grid.cell_centers(cells), goal[None]])
    return shortcut(grid, points) if smooth else points


def geodesic_length(grid: PlanningGrid, start: np.ndarray, goal: np.ndarray, band: float = 0.08,
                    cell: float = 0.01) -> float:
    """Metres of the shortest path from ``start`` to ``goal`` in the free space of the grid's fine mask; inf
    when there is none. The coarse grid's path keeps up to a cell more from corners than the free space
    needs (3 % too long round a wall's end), so it only finds the way: A* on ``cell``-metre cells within
    ``band`` metres of it, then string pulling on the fine mask, gives the length to about ``cell`` per corner."""
    coarse = plan_path(grid, start, goal, smooth=True)
    if coarse is None:
        return math.inf
    frame = grid.frame
    corridor = np.zeros(grid.fine.shape, np.uint8)
    pixels = np.round(frame.world_to_pixel(coarse)).astype(np.int32)
    cv2.polylines(corridor, [pixels], False, 1, thickness=2 * int(round(band / frame.resolution)) + 1)
    near = PlanningGrid.from_free_space(grid.fine & (corridor > 0), frame, cell)
    if not (near.cell_is_free(start) and near.cell_is_free(goal)):
        return path_length(coarse)
    cells = astar(near.free, near.to_cell(start), near.to_cell(goal))
    if cells is None:
        return path_length(coarse)
    points = np.concatenate([np.asarray(start, float)[None], near.cell_centers(cells), np.asarray(goal, float)[None]])
    return min(path_length(shortcut(PlanningGrid(grid.fine, frame, 1, grid.fine), points)), path_length(coarse))
