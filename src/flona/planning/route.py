"""Shortest routes that keep clear of obstacles where the passage allows, on an occupancy map.

A ``RouteGrid`` is an 8-connected graph of the coarse cells whose pixels are all at least the robot
radius from every obstacle (no corner cutting). A cell closer than ``radius + clearance`` to an
obstacle costs up to ``1 + clearance_weight`` times its length, so routes pass doors through their
middle and keep ``clearance`` metres from walls where there is room, and still squeeze through
passages narrower than that. One Dijkstra from the goal (scipy, compiled) gives the route from any
start: a few milliseconds for a 12 m x 10 m map at 5 cm cells, cheap enough for every training sample.
"""

from __future__ import annotations

import copy

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from flona.map_frame import MapFrame
from flona.planning.grid import GridRegions, PlanningGrid, free_space
from flona.planning.paths import resample, shortcut


class RouteGrid:
    """Routes on ``occupancy_map`` ((H, W) uint8, 0 = obstacle) for a robot of ``radius`` metres."""

    def __init__(self, occupancy_map: np.ndarray, frame: MapFrame, radius: float, cell: float = 0.05,
                 clearance: float = 0.0, clearance_weight: float = 4.0):
        if radius < 0 or cell <= 0 or clearance < 0 or clearance_weight < 0:
            raise ValueError(f"RouteGrid: radius, clearance, clearance_weight >= 0 and cell > 0 required, "
                             f"got {radius}, {clearance}, {clearance_weight}, {cell}")
        self.grid = PlanningGrid.from_free_space(free_space(occupancy_map, radius, frame.resolution), frame, cell)
        # shortcuts may only cut through space that already has the full clearance
        roomy = free_space(occupancy_map, radius + clearance, frame.resolution) if clearance > 0 else self.grid.fine
        self.roomy = PlanningGrid(roomy, frame, self.grid.factor, self.grid.free)
        free = self.grid.free
        self.index = -np.ones(free.shape, np.int64)
        self.cells = np.argwhere(free)
        self.index[free] = np.arange(len(self.cells))
        # metres from each free cell to the nearest cell outside the free space (the radius already taken off)
        spare = cv2.distanceTransform(np.pad(free, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        spare = (spare[1:-1, 1:-1] - 0.5) * self.grid.cell
        self.penalty = (clearance_weight * np.clip(1.0 - spare / clearance, 0.0, 1.0) if clearance > 0
                        else np.zeros_like(spare))
        self.centers = self.grid.cell_centers(self.cells)  # (n, 2) metres
        self._edges = self._edge_list(free)
        self._cell_penalty = self.penalty[free]  # (n,) in cell-index order, the graph's weights come from it
        self.graph = self._graph(self._cell_penalty)
        # regions as the graph connects them (no corner cutting): 0 off the free space, 1.. per region
        _, region = connected_components(self.graph, directed=False)
        labels = np.zeros(free.shape, np.int64)
        labels[free] = region + 1
        self.regions = GridRegions(self.grid, labels)
        self._towards: dict[int, np.ndarray] = {}  # goal cell index -> Dijkstra predecessors (the last few goals)

    def _edge_list(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E,) cell indices of both ends and the length in metres of every edge of the 8-connected graph of
        the ``free`` cells, each pair once, no corner cutting. Kept, so that re-weighting needs no search."""
        h, w = free.shape
        r, c = np.nonzero(free)
        first, second, lengths = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            r2, c2 = r + dr, c + dc
            ok = (r2 < h) & (c2 >= 0) & (c2 < w)
            ok[ok] = free[r2[ok], c2[ok]]
            if dr and dc:  # no corner cutting
                ok[ok] = free[r[ok] + dr, c[ok]] & free[r[ok], c[ok] + dc]
            first.append(self.index[r[ok], c[ok]])
            second.append(self.index[r2[ok], c2[ok]])
            lengths.append(np.full(int(ok.sum()), np.hypot(dr, dc) * self.grid.cell))
        return np.concatenate(first), np.concatenate(second), np.concatenate(lengths)

    def _graph(self, penalty: np.ndarray) -> sp.csr_matrix:
        """The graph whose edges cost their length x (1 + the mean ``penalty`` ((n,) per cell) of their ends)."""
        first, second, length = self._edges
        weights = length * (1.0 + 0.5 * (penalty[first] + penalty[second]))
        n = len(self.cells)
        return sp.csr_matrix((weights, (first, second)), shape=(n, n))

    def cells_near(self, points: np.ndarray, radius: float) -> np.ndarray:
        """(n,) bool: the free cells whose centre lies within ``radius`` metres of any of ``points`` ((K, 2)
        metres), looked for in a window of cells around each point (cheap for many points)."""
        points = np.asarray(points, float).reshape(-1, 2)
        near = np.zeros(len(self.cells), bool)
        if not len(points):
            return near
        reach = int(np.ceil(radius / self.grid.cell)) + 1
        offsets = np.stack(np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1), indexing="ij"),
                           -1).reshape(-1, 2)
        rows, cols = self.grid.frame.world_to_index(points)
        cells = np.stack([rows // self.grid.factor, cols // self.grid.factor], -1)[:, None] + offsets[None]  # (K, W, 2)
        h, w = self.index.shape
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        index = np.where(inside, self.index[np.clip(cells[..., 0], 0, h - 1), np.clip(cells[..., 1], 0, w - 1)], -1)
        found = index >= 0
        close = ((self.centers[np.where(found, index, 0)] - points[:, None]) ** 2).sum(-1) < radius ** 2
        near[index[found & close]] = True
        return near

    def cell_indices(self, points: np.ndarray) -> np.ndarray:
        """(K,) index (in ``cells`` order) of the free cell holding each of ``points`` ((K, 2) metres), -1 where
        the point lies on no free cell."""
        rows, cols = self.grid.frame.world_to_index(np.asarray(points, float).reshape(-1, 2))
        r, c = rows // self.grid.factor, cols // self.grid.factor
        h, w = self.index.shape
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        return np.where(inside, self.index[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)], -1)

    def with_penalty(self, extra: np.ndarray) -> "RouteGrid":
        """A copy whose cells cost ``1 + extra`` ((n,) per free cell, in ``cells`` order) times more on top of
        their clearance penalty: routes go around costly cells where there is another way and still through
        them where there is none (the regions stay the same)."""
        out = copy.copy(self)
        out.graph = self._graph(self._cell_penalty + np.asarray(extra, float))
        out._towards = {}
        return out

    def avoiding(self, points: np.ndarray, radius: float, weight: float) -> "RouteGrid":
        """A copy whose cells within ``radius`` metres of ``points`` ((K, 2) metres: obstacles met on the way,
        such as where the robot bumped) cost ``1 + weight`` times more (``with_penalty``)."""
        near = self.cells_near(points, radius)
        return self.with_penalty(np.where(near, weight, 0.0)) if near.any() else copy.copy(self)

    def _predecessors(self, goal: int) -> np.ndarray:
        """(n,) each cell's next cell towards cell ``goal`` (-9999 at the goal and off its region). Kept for the
        last 8 goals: an agent re-plans to the same goal at every step of an episode."""
        if goal not in self._towards:
            if len(self._towards) >= 8:
                self._towards.pop(next(iter(self._towards)))
            _, self._towards[goal] = dijkstra(self.graph, directed=False, indices=goal, return_predecessors=True)
        return self._towards[goal]

    @property
    def labels(self) -> np.ndarray:
        """(h, w) int: 0 off the free space, 1, 2, ... per region of the graph."""
        return self.regions.labels

    def snap(self, xy: np.ndarray, label: int = 0) -> tuple[int, int]:
        """The free cell of region ``label`` (0: any region) nearest to ``xy`` (metres)."""
        return self.regions.nearest(xy, label)

    def route(self, start: np.ndarray, goal: np.ndarray, smooth: bool = True, join: bool = True) -> np.ndarray | None:
        """(N, 2) metres from ``start`` to ``goal``, both exactly. ``join``: points off the free space (a pose
        next to a wall, a goal in furniture) or in another region are joined to the nearest free cell of the
        goal's region first, by a straight segment; ``join=False``: None unless both lie on free cells of
        one region (an expert's path, which must stay free all along)."""
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        if not join:
            a, b = self.regions.cell(start), self.regions.cell(goal)
            if not (self.grid.free[a] and self.grid.free[b] and self.labels[a] == self.labels[b]):
                return None
        goal_cell = self.snap(goal)
        start_cell = self.snap(start, int(self.labels[goal_cell]))
        pred = self._predecessors(int(self.index[goal_cell]))
        node, chain = int(self.index[start_cell]), []
        while node >= 0:
            chain.append(node)
            node = int(pred[node])
        if chain[-1] != int(self.index[goal_cell]):  # cannot happen: both cells lie in one region of the graph
            raise RuntimeError("RouteGrid.route: the start's cell is not connected to the goal's")
        points = np.concatenate([start[None], self.centers[chain], goal[None]])
        if not smooth:
            return points
        # the cell chain steps in 45 degree stairs: average them out (where that stays free), then cut
        # straight through the space that has the full clearance
        kernel = np.ones(5) / 5.0
        padded = np.pad(points, ((2, 2), (0, 0)), mode="edge")
        averaged = np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(2)], -1)
        averaged[[0, -1]] = points[[0, -1]]
        keep = self.grid.is_free(averaged)
        points[keep] = averaged[keep]
        return shortcut(self.roomy, points)


def route_ahead(route: np.ndarray, points: int, spacing: float) -> np.ndarray:
    """(points, 2): the route's points every ``spacing`` metres after its start, held at its end."""
    ahead = resample(route, spacing)[1: points + 1]
    if len(ahead) == 0:
        ahead = route[-1:]
    return np.concatenate([ahead, np.repeat(ahead[-1:], points - len(ahead), axis=0)])
