"""What the robot's camera can see of an obstacle straight ahead, per distance and height.

A box (0.4 x 0.4 m footprint, height h) stands on the floor d metres ahead of a level camera at the world's
height, rendered with pybullet as the data and rollouts render (flona.sim); a box counts as seen when at least
``--min-pixels`` of its pixels are in the image. Printed per field of view: the pixel count per (h, d) and the
nearest distance at which each height is still seen, beside the pinhole bound (the image's lower edge meets the
box's far top edge: d + depth = (camera height - h) / tan(fov / 2)).

    python benchmarks/camera_visibility.py                       # 45 and 90 deg, 96 px, camera at 0.85 m
    python benchmarks/camera_visibility.py --fov 45 --height 1.7
"""

from __future__ import annotations

import argparse

import numpy as np
import pybullet as pb

from flona.sim.camera import CameraConfig, view_target
from flona.sim.world import SimWorld

DEPTH = 0.4  # metres: the box's extent along the view (and across it)


def box_pixels(world: SimWorld, distance: float, height: float) -> int:
    """Pixels of a box ``height`` m tall whose near face is ``distance`` m ahead of the camera at the origin."""
    half = [DEPTH / 2, DEPTH / 2, height / 2]
    shape = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=world.client)
    body = pb.createMultiBody(0, -1, shape, [distance + DEPTH / 2, 0.0, height / 2], physicsClientId=world.client)
    eye, target = view_target(0.0, 0.0, 0.0, world.camera.height)
    r = world.camera.resolution
    _, _, _, _, seg = pb.getCameraImage(r, r, pb.computeViewMatrix(eye, target, [0, 0, 1]), world._projection,
                                        renderer=pb.ER_TINY_RENDERER, physicsClientId=world.client)
    pb.removeBody(body, physicsClientId=world.client)
    return int((np.asarray(seg).reshape(r, r) == body).sum())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fov", type=float, nargs="+", default=[45.0, 90.0], help="degrees (square images)")
    parser.add_argument("--height", type=float, default=0.85, help="camera height, metres")
    parser.add_argument("--resolution", type=int, default=96)
    parser.add_argument("--obstacles", type=float, nargs="+", default=[0.15, 0.3, 0.45, 0.6, 0.75],
                        help="obstacle heights, metres")
    parser.add_argument("--distances", type=float, nargs="+",
                        default=[0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5])
    parser.add_argument("--min-pixels", type=int, default=3)
    args = parser.parse_args(argv)
    for fov in args.fov:
        with SimWorld(CameraConfig(height=args.height, fov=fov, resolution=args.resolution)) as world:
            counts = {h: [box_pixels(world, d, h) for d in args.distances] for h in args.obstacles}
        print(f"\nfov {fov:g} deg, camera at {args.height:g} m, {args.resolution} px: box pixels per distance (m)")
        print("| height m | " + " | ".join(f"{d:g}" for d in args.distances) + " | seen from (m) | pinhole bound (m) |")
        print("|---" * (len(args.distances) + 3) + "|")
        for h, row in counts.items():
            seen = [d for d, n in zip(args.distances, row) if n >= args.min_pixels]
            bound = max(0.0, (args.height - h) / np.tan(np.radians(fov / 2)) - DEPTH)
            print(f"| {h:g} | " + " | ".join(str(n) for n in row)
                  + f" | {min(seen) if seen else 'never':} | {bound:.2f} |")


if __name__ == "__main__":
    main()
