"""A scene in pybullet (DIRECT mode: no GUI, no display) with the agent's camera."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import trimesh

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

    def render(self, x: float, y: float, yaw: float) -> np.ndarray:
        """(R, R, 3) uint8 RGB image from (x, y) metres facing ``yaw`` radians, with the CPU renderer."""
        eye, target = view_target(x, y, yaw, self.camera.height)
        view = pb.computeViewMatrix(eye, target, [0, 0, 1])
        r = self.camera.resolution
        _, _, rgba, _, _ = pb.getCameraImage(
            r, r, view, self._projection, renderer=pb.ER_TINY_RENDERER, shadow=0,
            lightDirection=LIGHT_DIRECTION, flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(r, r, 4)[:, :, :3]

    def close(self) -> None:
        if self.client >= 0 and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = -1

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
