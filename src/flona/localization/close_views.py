"""Close views for the obstacle sensor: frames rendered at poses near an obstacle, facing it.

The expert episodes keep their clearance, so their frames rarely look at anything nearer than half a metre,
and a sensor trained on them reads near obstacles too far; these are the views a robot has just before it
bumps. Poses lie inside the building, their distance to the nearest obstacle of the traversability map drawn
uniformly in ``distance`` (metres; the near end is the robot radius: the robot is never closer), facing that
obstacle's nearest point turned by up to half the field of view, so that the point stays in view.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from flona.localization.table import interior_mask
from flona.map_frame import MapFrame

DISTANCE_BIN = 0.01  # metres: poses drawn evenly over distance bins this wide, not over area


def close_view_poses(trav_map: np.ndarray, floor_plan: np.ndarray, frame: MapFrame, count: int,
                     distance: tuple[float, float], fov: float, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) float64 [x, y, yaw] poses (metres, radians) of the module doc; (0, 3) where the scene has no
    interior pixel in the distance range. Maps (H, W) uint8, 0 = obstacle."""
    near, far = float(distance[0]), float(distance[1])
    if not 0 <= near < far:
        raise ValueError(f"data.close_view_distance must be [near, far] metres with 0 <= near < far, got {distance}")
    dist, (obstacle_rows, obstacle_cols) = ndimage.distance_transform_edt(trav_map > 0, return_indices=True)
    dist = dist * frame.resolution
    rows, cols = np.nonzero(interior_mask(floor_plan) & (dist >= near) & (dist <= far))
    if rows.size == 0 or count <= 0:
        return np.zeros((0, 3))
    bins = ((dist[rows, cols] - near) / DISTANCE_BIN).astype(int)
    weight = 1.0 / np.bincount(bins)[bins]  # every distance bin equally likely
    pick = rng.choice(rows.size, size=count, p=weight / weight.sum())
    r, c = rows[pick], cols[pick]
    xy = frame.index_to_world(r, c)
    target = frame.index_to_world(obstacle_rows[r, c], obstacle_cols[r, c])
    bearing = np.arctan2(target[:, 1] - xy[:, 1], target[:, 0] - xy[:, 0])
    yaw = bearing + np.radians(fov) / 2 * rng.uniform(-1, 1, count)
    return np.column_stack([xy, np.angle(np.exp(1j * yaw))])


def render_views(scene_dict: dict, camera: dict, poses: np.ndarray) -> np.ndarray:
    """(N, R, R, 3) uint8 frames of the generated scene ``scene_dict`` (scene.json's "scene") seen by ``camera``
    (its "camera") from the (N, 3) poses."""
    from flona.scenes import Scene
    from flona.sim.camera import CameraConfig
    from flona.sim.world import SimWorld  # pybullet only where frames are rendered

    cam = CameraConfig(**camera)
    with SimWorld(cam) as world:
        world.load_scene(Scene.from_dict(scene_dict))
        if len(poses) == 0:
            return np.zeros((0, cam.resolution, cam.resolution, 3), np.uint8)
        return np.stack([world.render(x, y, yaw) for x, y, yaw in poses])
