"""Floor plan and traversability map of a scene, rasterised from its meshes (1 cm per pixel).

- floor plan: the structure (walls) cut to the obstacle band and projected down; furniture absent.
- traversability: the floor, minus every piece of geometry inside the obstacle band
  (0.15 m to 1.70 m above the floor, as the paper), furniture included. 0 = obstacle, 255 = free.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh

from flona.map_frame import DEFAULT_RESOLUTION, MapFrame
from flona.scenes.scene import STRUCTURE_KINDS, Scene

FREE, OBSTACLE = 255, 0
SUBPIXEL_BITS = 4  # cv2.fillPoly fixed-point precision


def map_frame_for(scene: Scene, resolution: float = DEFAULT_RESOLUTION, margin: float = 0.5) -> MapFrame:
    """A square map centred on the origin that holds the footprint plus ``margin`` metres."""
    f = scene.layout.footprint
    half = max(abs(f.x0), abs(f.x1), abs(f.y0), abs(f.y1)) + margin
    side = 2 * int(np.ceil(half / resolution))
    return MapFrame(side, side, resolution)


def clip_to_band(mesh: trimesh.Trimesh, z_min: float, z_max: float) -> trimesh.Trimesh | None:
    """The closed part of the closed ``mesh`` between heights ``z_min`` and ``z_max`` (None if empty)."""
    lo, hi = mesh.bounds[:, 2]
    if hi <= z_min or lo >= z_max:
        return None
    if lo < z_min:
        mesh = trimesh.intersections.slice_mesh_plane(mesh, [0, 0, 1], [0, 0, z_min], cap=True)
    if len(mesh.faces) and mesh.bounds[1, 2] > z_max:
        mesh = trimesh.intersections.slice_mesh_plane(mesh, [0, 0, -1], [0, 0, z_max], cap=True)
    return mesh if len(mesh.faces) else None


def project(meshes: list[trimesh.Trimesh], frame: MapFrame) -> np.ndarray:
    """(H, W) bool: pixels covered by the vertical projection of any triangle of ``meshes``."""
    mask = np.zeros((frame.height, frame.width), np.uint8)
    for mesh in meshes:
        tri = mesh.vertices[mesh.faces][:, :, :2]  # (F, 3, 2) metres
        px = np.round(frame.world_to_pixel(tri) * (1 << SUBPIXEL_BITS)).astype(np.int32)
        for triangle in px:  # one call per triangle: fillPoly on many polygons fills by parity
            cv2.fillConvexPoly(mask, triangle, 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return mask.astype(bool)


def band_meshes(scene: Scene, kinds: tuple[str, ...], band: tuple[float, float]) -> list[trimesh.Trimesh]:
    clipped = (clip_to_band(m, *band) for p in scene.parts_of(*kinds) for m in p.meshes())
    return [m for m in clipped if m is not None]


def floor_plan(scene: Scene, frame: MapFrame, band: tuple[float, float] = (0.15, 1.70)) -> np.ndarray:
    """(H, W) uint8 floor plan: 0 on walls, 255 elsewhere."""
    walls = project(band_meshes(scene, STRUCTURE_KINDS, band), frame)
    return np.where(walls, OBSTACLE, FREE).astype(np.uint8)


def traversability_map(scene: Scene, frame: MapFrame, band: tuple[float, float] = (0.15, 1.70)) -> np.ndarray:
    """(H, W) uint8: 255 where the floor is free of geometry in the obstacle band, 0 elsewhere."""
    floor = project([m for p in scene.parts_of("floor") for m in p.meshes()], frame)
    kinds = tuple(sorted({p.kind for p in scene.parts} - {"floor"}))
    obstacles = project(band_meshes(scene, kinds, band), frame)
    return np.where(floor & ~obstacles, FREE, OBSTACLE).astype(np.uint8)
