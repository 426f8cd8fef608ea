"""Figures people would rather look at than read: maps in world coordinates, paths, frame strips."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from flona.map_frame import MapFrame


def show_map(ax: plt.Axes, image: np.ndarray, frame: MapFrame, title: str | None = None, crop: float = 0.3):
    """Draw a (H, W) map in world metres (x to the right, y down as on the image), cropped to its content."""
    ax.imshow(image, cmap="gray", vmin=0, vmax=255, extent=frame.extent, interpolation="nearest")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    background = image[0, 0]  # white around a floor plan, black around a traversability map
    content = np.argwhere(image != background) if (image != background).any() else np.argwhere(image >= 0)
    (r0, c0), (r1, c1) = content.min(0), content.max(0)
    (x0, y0), (x1, y1) = frame.index_to_world(np.array([r0, r1]), np.array([c0, c1]))
    ax.set_xlim(x0 - crop, x1 + crop)
    ax.set_ylim(y1 + crop, y0 - crop)
    if title:
        ax.set_title(title)


def show_paths(ax: plt.Axes, paths: list[np.ndarray], colors=None, label: str | None = None, **kwargs):
    """Draw (T, >= 2) paths in metres with a dot at the start and a cross at the goal."""
    colors = colors or plt.cm.tab10(np.linspace(0, 1, max(len(paths), 1)))
    for i, (path, color) in enumerate(zip(paths, colors)):
        ax.plot(path[:, 0], path[:, 1], color=color, lw=1.5, label=label if i == 0 else None, **kwargs)
        ax.plot(*path[0, :2], "o", color=color, ms=4)
        ax.plot(*path[-1, :2], "x", color=color, ms=6, mew=2)


def frame_strip(frames: list[np.ndarray], gap: int = 2) -> np.ndarray:
    """Concatenate (H, W, 3) frames side by side with white gaps."""
    h = frames[0].shape[0]
    spacer = np.full((h, gap, 3), 255, np.uint8)
    parts = []
    for f in frames:
        parts += [f, spacer]
    return np.concatenate(parts[:-1], axis=1)
