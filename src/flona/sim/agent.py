"""The robot's body in pybullet: an upright cylinder used for contact checks against the scene.

A check moves the cylinder, asks the broadphase which scene bodies' boxes overlap it and computes
closest points against those (``getClosestPoints``): a fresh computation every time. Contact
points of ``performCollisionDetection`` come from persistent manifolds instead, which keep points
of earlier positions when a body is teleported, so the answer depended on the order of the checks
(measured: 1 of 3,000 random points changed with the order).

The body has a mass (pybullet gives a body of mass 0 no contacts with static geometry; the world's
gravity is off, and the body is never stepped, only moved) and is drawn fully transparent: pybullet
renders a body without a visual shape by its collision shape, and the cylinder, left where the last
check put it (maybe another episode's position in the same world), would show in the frames.
Floor parts are skipped; the cylinder also stands ``lift`` metres above the floor.
"""

from __future__ import annotations

from flona.sim.world import SimWorld, pb

IDENTITY = (0.0, 0.0, 0.0, 1.0)
AABB_MARGIN = 0.01  # metres added around the cylinder for the broadphase query


class AgentBody:
    """A cylinder of ``radius`` x ``height`` metres in the scene loaded in ``world``.

    Create it after ``world.load_scene`` (loading a scene removes every body, this one included).
    """

    def __init__(self, world: SimWorld, radius: float = 0.18, height: float = 0.85, lift: float = 0.01):
        if world.scene is None:
            raise ValueError("AgentBody needs a world with a loaded scene (call world.load_scene first)")
        if radius <= 0 or height <= 0 or lift < 0:
            raise ValueError(f"AgentBody: radius and height must be positive and lift >= 0, "
                             f"got {radius}, {height}, {lift}")
        self.client = world.client
        self.radius, self.height, self.z = radius, height, lift + height / 2
        shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=self.client)
        self.body = pb.createMultiBody(1.0, shape, -1, [0.0, 0.0, self.z], physicsClientId=self.client)
        pb.changeVisualShape(self.body, -1, rgbaColor=[1.0, 1.0, 1.0, 0.0], physicsClientId=self.client)
        self.skipped = {self.body} | {b for b, p in zip(world.bodies, world.scene.parts) if p.kind == "floor"}

    def collides(self, x: float, y: float) -> bool:
        """Whether the cylinder standing at (x, y) metres penetrates any non-floor geometry."""
        c = self.client
        pb.resetBasePositionAndOrientation(self.body, [float(x), float(y), self.z], IDENTITY, physicsClientId=c)
        r, h = self.radius + AABB_MARGIN, self.height / 2 + AABB_MARGIN
        near = pb.getOverlappingObjects([x - r, y - r, self.z - h], [x + r, y + r, self.z + h], physicsClientId=c)
        for body in {uid for uid, _ in near or ()} - self.skipped:
            # points closer than 0 m: penetration (touching within pybullet's margin reports >= 0)
            if any(p[8] < 0.0 for p in pb.getClosestPoints(self.body, body, 0.0, physicsClientId=c)):
                return True
        return False
