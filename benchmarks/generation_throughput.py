"""Generation throughput against raw pybullet rendering of the same scenes and camera.

    python benchmarks/generation_throughput.py [--world small] [--scenes 6] [--resolution R]

Prints images/s of (1) the full generator with 1 worker (scene building, maps, A*, rendering,
PNG writing), (2) raw ``getCameraImage`` over the very same poses in one process, their ratio
(target >= 0.8), and (3) the generator with 2 workers and its speed-up over 1.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from omegaconf import OmegaConf

from flona.config import compose
from flona.data.episodes import trajectory_yaws
from flona.data.generation import generate_world
from flona.data.reader import FloNaDataset
from flona.scenes import Scene
from flona.sim.camera import CameraConfig
from flona.sim.world import SimWorld


def raw_render_rate(root: Path) -> tuple[float, int]:
    """Images/s of bare rendering over every pose of the generated dataset at ``root``."""
    ds = FloNaDataset(root)
    seconds, images = 0.0, 0
    world = None
    for entry in ds.scenes():
        meta = ds.scene_meta(entry.name)
        if world is None:
            world = SimWorld(CameraConfig(**meta["camera"]))
        world.load_scene(Scene.from_dict(meta["scene"]))
        poses = []
        for k in ds.trajectory_ids(entry.name):
            traj = ds.trajectory(entry.name, k)
            poses += list(zip(traj[:, 0], traj[:, 1], trajectory_yaws(traj)))
        t = time.perf_counter()
        for x, y, yaw in poses:
            world.render(x, y, yaw)
        seconds += time.perf_counter() - t
        images += len(poses)
    world.close()
    return images / seconds, images


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="small")
    parser.add_argument("--scenes", type=int, default=6, help="scenes per run, spread over the size classes")
    parser.add_argument("--resolution", type=int, default=None, help="override the preset's camera resolution")
    args = parser.parse_args()
    overrides = [f"world={args.world}"]
    per_class = {"small": args.scenes // 3, "medium": args.scenes - 2 * (args.scenes // 3), "large": args.scenes // 3}
    overrides.append("world.scenes={" + ", ".join(f"{k}: {v}" for k, v in per_class.items()) + "}")
    if args.resolution:
        overrides.append(f"world.camera.resolution={args.resolution}")
    world = compose("generate", overrides).world
    print(f"world {args.world}: {OmegaConf.to_container(world.scenes)} scenes, "
          f"{world.camera.resolution} px, fov {world.camera.fov} deg")
    with tempfile.TemporaryDirectory() as tmp:
        rates = {}
        for workers in (1, 2):
            root = Path(tmp) / f"w{workers}"
            summary = generate_world(root, world, seed=0, workers=workers, show_progress=False)
            rates[workers] = summary["images"] / summary["seconds"]
            print(f"generator, {workers} worker(s): {summary['images']} images in {summary['seconds']:.1f} s "
                  f"= {rates[workers]:.0f} img/s")
        raw, n = raw_render_rate(Path(tmp) / "w1")
        print(f"raw pybullet render, 1 process: {n} images = {raw:.0f} img/s")
    print(f"generator / raw, per worker: {rates[1] / raw:.2f} (target >= 0.8)")
    print(f"scaling 1 -> 2 workers: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
