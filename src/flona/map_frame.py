"""The one conversion between world metres and map pixels (the official FloNa convention).

World frame in metres; on a map image x runs along columns and y along rows, the origin at the
image centre: ``col = x / res + W / 2``, ``row = y / res + H / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_RESOLUTION = 0.01  # metres per pixel


@dataclass(frozen=True)
class MapFrame:
    """Pixel grid of a map image: ``height`` x ``width`` pixels of ``resolution`` metres."""

    height: int
    width: int
    resolution: float = DEFAULT_RESOLUTION

    @classmethod
    def for_image(cls, image: np.ndarray, resolution: float = DEFAULT_RESOLUTION) -> "MapFrame":
        return cls(int(image.shape[0]), int(image.shape[1]), float(resolution))

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) metres [x, y] -> (..., 2) continuous pixel coordinates [col, row]."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack(
            [xy[..., 0] / self.resolution + self.width / 2, xy[..., 1] / self.resolution + self.height / 2], -1
        )

    def pixel_to_world(self, colrow: np.ndarray) -> np.ndarray:
        """(..., 2) pixel coordinates [col, row] -> (..., 2) metres [x, y]."""
        colrow = np.asarray(colrow, dtype=np.float64)
        return np.stack(
            [(colrow[..., 0] - self.width / 2) * self.resolution, (colrow[..., 1] - self.height / 2) * self.resolution],
            -1,
        )

    def world_to_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 2) metres -> integer (rows, cols) of the pixels containing the points."""
        colrow = np.floor(self.world_to_pixel(xy)).astype(np.int64)
        return colrow[..., 1], colrow[..., 0]

    def index_to_world(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Integer pixel indices -> (..., 2) metres of the pixel centres."""
        return self.pixel_to_world(np.stack([np.asarray(cols) + 0.5, np.asarray(rows) + 0.5], -1))

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) metres -> (...) bool, True where the point lies on the image."""
        rows, cols = self.world_to_index(xy)
        return (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres, for plotting with imshow(origin='upper')."""
        half_w, half_h = self.width / 2 * self.resolution, self.height / 2 * self.resolution
        return (-half_w, half_w, half_h, -half_h)
