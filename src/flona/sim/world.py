"""A scene in pybullet (DIRECT mode: no GUI, no display) with the agent's camera."""

from __future__ import annotations

import ctypes
import os
import sys

import numpy as np
import trimesh


def _import_pybullet_quietly():
    """pybullet prints its build date through C stdio on import; keep users' logs clean."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved, devnull = (os.dup(1), os.dup(2)), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    try:
        import pybullet

        ctypes.CDLL(None).fflush(None)
    finally:
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
    return pybullet


pb = _import_pybullet_quietly()

from flona.scenes.scene import Scene
from flona.sim.camera import CameraConfig, view_target

LIGHT_DIRECTION = (0.4, 0.3, 1.0)  # a high light, slightly off vertical, so walls shade differently


def _visual_arrays(mesh: trimesh.Trimesh) -> tuple[list, list, list]:
    """Unshared vertices with face normals, so that boxes are flat-shaded."""
    vertices = mesh.vertices[mesh.faces].reshape(-1, 3)
    normals = np.repeat(mesh.face_normals, 3, axis=0)
    return vertices.tolist(), list(range(len(vertices))), normals.tolist()


class SimWorld:
    """One pybullet client holding one scene at a time; renders the agent's camera."""

    def __init__(self, camera: CameraConfig):
        self.camera = camera
        self.client = pb.connect(pb.DIRECT)
        self.bodies: list[int] = []
        self.scene: Scene | None = None
        self._projection = pb.computeProjectionMatrixFOV(camera.fov, 1.0, camera.near, camera.far)

    def load_scene(self, scene: Scene) -> None:
        """Replace the current scene by ``scene``: one static body per part."""
        pb.resetSimulation(physicsClientId=self.client)
        pb.setGravity(0, 0, 0, physicsClientId=self.client)
        self.bodies = []
        for part in scene.parts:
            mesh = part.mesh()
            vertices, indices, normals = _visual_arrays(mesh)
            visual = pb.createVisualShape(pb.GEOM_MESH, vertices=vertices, indices=indices, normals=normals,
                                          rgbaColor=list(part.color), physicsClientId=self.client)
            collision = pb.createCollisionShape(pb.GEOM_MESH, vertices=mesh.vertices.tolist(),
                                                indices=mesh.faces.ravel().tolist(),
                                                flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=self.client)
            self.bodies.append(pb.createMultiBody(0, collision, visual, physicsClientId=self.client))
        self.scene = scene

    def _view(self, x: float, y: float, yaw: float) -> list:
        """pybullet's view matrix of the agent's camera at (x, y) metres facing ``yaw`` radians."""
        eye, target = view_target(x, y, yaw, self.camera.height)
        return pb.computeViewMatrix(eye, target, [0, 0, 1])

    def render(self, x: float, y: float, yaw: float) -> np.ndarray:
        """(R, R, 3) uint8 RGB image from (x, y) metres facing ``yaw`` radians, with the CPU renderer."""
        r = self.camera.resolution
        _, _, rgba, _, _ = pb.getCameraImage(
            r, r, self._view(x, y, yaw), self._projection, renderer=pb.ER_TINY_RENDERER, shadow=0,
            lightDirection=LIGHT_DIRECTION, flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(r, r, 4)[:, :, :3]

    def render_depth(self, x: float, y: float, yaw: float) -> np.ndarray:
        """(R, R) float32 planar depth (metres along the optical axis) of the view ``render`` gives."""
        r, near, far = self.camera.resolution, self.camera.near, self.camera.far
        _, _, _, buffer, _ = pb.getCameraImage(r, r, self._view(x, y, yaw), self._projection,
                                               renderer=pb.ER_TINY_RENDERER,
                                               flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        buffer = np.asarray(buffer, dtype=np.float64).reshape(r, r)
        return (far * near / (far - (far - near) * buffer)).astype(np.float32)  # the z-buffer made linear

    def render_top_view(self, resolution: int = 512, ceiling: float | None = None) -> tuple[np.ndarray, float]:
        """(R, R, 3) near-orthographic view from above of the loaded scene, cut just below the ceiling.

        Returns the image and its side in metres (centred on the origin, x to the right, y down).
        """
        f = self.scene.layout.footprint
        side = 2 * max(abs(f.x0), abs(f.x1), abs(f.y0), abs(f.y1)) + 1.0
        ceiling = ceiling if ceiling is not None else min(b.center[2] - b.size[2] / 2
                                                           for p in self.scene.parts_of("ceiling") for b in p.boxes)
        distance = 100.0  # far away with a narrow field of view: almost orthographic
        fov = float(np.degrees(2 * np.arctan(side / 2 / (distance - ceiling))))
        # from above, +x right means +y up; flipped afterwards so that +y runs down as on the maps
        view = pb.computeViewMatrix([0, 0, distance], [0, 0, 0], [0, 1, 0])
        projection = pb.computeProjectionMatrixFOV(fov, 1.0, distance - ceiling + 0.05, distance + 1.0)
        _, _, rgba, _, _ = pb.getCameraImage(resolution, resolution, view, projection, renderer=pb.ER_TINY_RENDERER,
                                             shadow=0, lightDirection=LIGHT_DIRECTION,
                                             flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        image = np.asarray(rgba, dtype=np.uint8).reshape(resolution, resolution, 4)[::-1, :, :3]
        return np.ascontiguousarray(image), side * distance / (distance - ceiling)

    def close(self) -> None:
        if self.client >= 0 and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = -1

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
