"""The ray-cast table of a floor plan: distances to the wall from every cell of a 0.1 m grid in
36 world directions (10 degrees apart), truncated at 10 m, as F3Loc precomputes it.

A camera facing orientation ``o`` sees the table's directions ``o + offsets``: orientations are index
shifts of one 360-degree fan of rays per cell. Tables are cached per scene as .npy files.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import label

from flona.io import atomic_save_npy
from flona.planning.raycast import RayCaster, free_mask
from flona.map_frame import MapFrame


@dataclass
class RayTable:
    """Ray distances of a grid of cells.

    ``depths``: (Gy, Gx, O) float32 metres, ``depths[r, c, k]`` = distance from the centre of cell (r, c)
    along world angle ``k * 2 pi / O``; NaN in skipped cells (on walls or outside the valid mask).
    Cell (r, c) is centred at world (x0 + c * cell, y0 + r * cell): rows follow y, columns x.
    """

    depths: np.ndarray
    x0: float
    y0: float
    cell: float
    max_range: float
    _windows: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if self.depths.ndim != 3:
            raise ValueError(f"depths must be (Gy, Gx, O), got shape {self.depths.shape}")

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.depths.shape)

    @property
    def n_orientations(self) -> int:
        return self.depths.shape[2]

    @property
    def orientation_step(self) -> float:
        """Radians between neighbouring orientations."""
        return 2 * np.pi / self.n_orientations

    @property
    def valid(self) -> np.ndarray:
        """(Gy, Gx) bool: cells that hold distances."""
        return ~np.isnan(self.depths[:, :, 0])

    def cell_xy(self, rows, cols) -> np.ndarray:
        """World metres (..., 2) of cell centres."""
        return np.stack([self.x0 + np.asarray(cols) * self.cell, self.y0 + np.asarray(rows) * self.cell], -1)

    def nearest_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer (rows, cols) of the cells nearest to world points (..., 2), clipped to the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        cols = np.clip(np.round((xy[..., 0] - self.x0) / self.cell), 0, self.depths.shape[1] - 1)
        rows = np.clip(np.round((xy[..., 1] - self.y0) / self.cell), 0, self.depths.shape[0] - 1)
        return rows.astype(np.int64), cols.astype(np.int64)

    def pose_of(self, rows, cols, orientations) -> np.ndarray:
        """(..., 3) [x, y, yaw] of cell indices and orientation indices (yaw wrapped to [-pi, pi))."""
        xy = self.cell_xy(rows, cols)
        yaw = np.asarray(orientations) * self.orientation_step
        return np.concatenate([xy, ((yaw + np.pi) % (2 * np.pi) - np.pi)[..., None]], -1)

    def windows(self, offsets: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Rays of every valid cell and orientation at orientation ``offsets`` (index steps, positive =
        counter-clockwise): ((C,) flat indices of the valid cells, (len(offsets), C, O) float32 metres with
        ``[k, i, o]`` = the ray at orientation ``o + offsets[k]`` of valid cell ``i``)."""
        key = tuple(int(o) for o in offsets)
        if key not in self._windows:
            flat = np.flatnonzero(self.valid.ravel())
            fans = self.depths.reshape(-1, self.n_orientations)[flat]  # (C, O)
            self._windows[key] = (flat, np.stack([np.roll(fans, -k, axis=1) for k in key]))
        return self._windows[key]

    def binned_windows(self, offsets: tuple[int, ...], scales: np.ndarray, edges: np.ndarray) -> np.ndarray:
        """(len(offsets), C, O) int16: the bin of each ray of ``windows(offsets)`` times its ``scales`` (one per
        offset, e.g. the cosine that turns a ray into a column depth) among the bins bounded by ``edges``
        (K + 1,) metres, increasing: 0 .. K - 1 (clamped at the outer bins), K for rays that reach the table's
        max_range (distances truncated there: the wall lies at or beyond it). Cached like ``windows``."""
        scales, edges = np.asarray(scales, np.float64), np.asarray(edges, np.float64)
        if scales.shape != (len(offsets),) or edges.ndim != 1 or len(edges) < 2 or len(edges) > 32767:
            raise ValueError(f"need one scale per offset and 2..32767 increasing edges, got shapes {scales.shape}, "
                             f"{edges.shape}")
        key = ("binned", tuple(int(o) for o in offsets), scales.tobytes(), edges.tobytes())
        if key not in self._windows:
            _, windows = self.windows(offsets)
            index = np.empty(windows.shape, np.int16)
            for k, (rays, scale) in enumerate(zip(windows, scales)):
                bins = np.searchsorted(edges[1:-1], rays * scale).astype(np.int16)
                index[k] = np.where(rays >= self.max_range * (1 - 1e-6), len(edges) - 1, bins)
            self._windows[key] = index
        return self._windows[key]


def table_grid(frame: MapFrame, cell: float) -> tuple[float, float, int, int]:
    """(x0, y0, Gx, Gy): cells centred on world multiples of ``cell`` metres that lie on the map."""
    if not cell > 0:
        raise ValueError(f"cell must be positive, got {cell}")
    half_w, half_h = frame.width / 2 * frame.resolution, frame.height / 2 * frame.resolution
    kx0, ky0 = int(np.ceil(-half_w / cell - 1e-9)), int(np.ceil(-half_h / cell - 1e-9))
    kx1, ky1 = int(np.ceil(half_w / cell - 1e-9)), int(np.ceil(half_h / cell - 1e-9))  # exclusive
    return kx0 * cell, ky0 * cell, kx1 - kx0, ky1 - ky0


def interior_mask(floor_plan: np.ndarray) -> np.ndarray:
    """(H, W) bool: free pixels not connected to the map border (inside the building's outer walls).

    A floor plan whose outer walls leave an opening has no such inside: then all free pixels are returned.
    """
    free = free_mask(floor_plan)
    labels, _ = label(free)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    inside = free & ~np.isin(labels, border[border > 0])
    return inside if inside.any() else free


def build_table(floor_plan: np.ndarray, frame: MapFrame, cell: float = 0.1, n_orientations: int = 36,
                max_range: float = 10.0, valid_mask: np.ndarray | None = None,
                interior_only: bool = False) -> RayTable:
    """Ray-cast table of ``floor_plan`` ((H, W) uint8, 0 = wall, on ``frame``).

    Cells whose centre pixel is a wall, or False in the optional (H, W) bool ``valid_mask``, or (with
    ``interior_only``) outside the building (see ``interior_mask``) are skipped.
    """
    if n_orientations < 1:
        raise ValueError(f"n_orientations must be positive, got {n_orientations}")
    caster = RayCaster(floor_plan, frame, max_range)
    x0, y0, gx, gy = table_grid(frame, cell)
    allowed = interior_mask(floor_plan) if interior_only else free_mask(floor_plan)
    if valid_mask is not None:
        if valid_mask.shape != allowed.shape:
            raise ValueError(f"valid_mask shape {valid_mask.shape} does not match the floor plan {allowed.shape}")
        allowed = allowed & valid_mask.astype(bool)
    rows, cols = np.meshgrid(np.arange(gy), np.arange(gx), indexing="ij")
    centres = np.stack([x0 + cols * cell, y0 + rows * cell], -1).reshape(-1, 2)
    prow, pcol = frame.world_to_index(centres)
    ok = allowed[np.clip(prow, 0, frame.height - 1), np.clip(pcol, 0, frame.width - 1)]
    depths = np.full((gy * gx, n_orientations), np.nan, dtype=np.float32)
    depths[ok] = caster.cast(centres[ok], np.arange(n_orientations) * (2 * np.pi / n_orientations))
    return RayTable(depths.reshape(gy, gx, n_orientations), x0, y0, float(cell), float(max_range))


def _cache_key(floor_plan: np.ndarray, frame: MapFrame, params: tuple, valid_mask: np.ndarray | None) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(floor_plan).tobytes())
    if valid_mask is not None:
        h.update(np.ascontiguousarray(valid_mask.astype(bool)).tobytes())
    h.update(repr((floor_plan.shape, str(floor_plan.dtype), frame, params)).encode())
    return h.hexdigest()[:16]


def load_or_build_table(floor_plan: np.ndarray, frame: MapFrame, cache_dir: str | Path | None, name: str,
                        cell: float = 0.1, n_orientations: int = 36, max_range: float = 10.0,
                        valid_mask: np.ndarray | None = None, interior_only: bool = False) -> RayTable:
    """The table of scene ``name`` (arguments as ``build_table``), read from ``cache_dir`` when an up-to-date
    one is there, else built (and written atomically there). The file name carries a hash of the floor plan
    and the parameters, so a changed map or setting never reads a stale table. ``cache_dir=None``: no cache."""
    if cache_dir is None:
        return build_table(floor_plan, frame, cell, n_orientations, max_range, valid_mask, interior_only)
    params = (float(cell), int(n_orientations), float(max_range), bool(interior_only))
    key = _cache_key(floor_plan, frame, params, valid_mask)
    path = Path(cache_dir) / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}_raytable_{key}.npy"
    x0, y0, gx, gy = table_grid(frame, cell)
    if path.is_file():
        depths = np.load(path)
        if depths.shape == (gy, gx, n_orientations) and depths.dtype == np.float32:
            return RayTable(depths, x0, y0, float(cell), float(max_range))
    table = build_table(floor_plan, frame, cell, n_orientations, max_range, valid_mask, interior_only)
    atomic_save_npy(path, table.depths)
    return table
