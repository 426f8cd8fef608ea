"""Generation throughput against raw pybullet rendering of the same scenes and camera, and per shard count.

    python benchmarks/generation_throughput.py [--world small] [--scenes 6] [--resolution R]
    python benchmarks/generation_throughput.py --shards 1 2 3 [--world tiny] [--scenes 3]

Prints images/s of (1) the full generator with 1 worker (scene building, maps, A*, rendering,
PNG writing), (2) raw ``getCameraImage`` over the very same poses in one process, their ratio
(target >= 0.8), and (3) the generator with 2 workers and its speed-up over 1.

With ``--shards``: the same world made by K jobs at once (``python -m flona.generate shards=K shard=i
workers=1``, K processes started together, as a multirun's jobs run), for each K: wall time from the start of
the first to the end of the last, images/s, and the speed-up over one job; the worlds are checked to be
byte-identical.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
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


def _digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + p.read_bytes())
    return h.hexdigest()


def shard_rates(overrides: list[str], counts: list[int], tmp: Path) -> None:
    """The world of ``overrides`` made by K jobs at once, for each K in ``counts``."""
    base, digests = None, set()
    for k in counts:
        out = tmp / f"shards{k}"
        cmd = [sys.executable, "-m", "flona.generate", *overrides, f"out_dir={out}", "seed=0", "workers=1",
               "progress=false", f"shards={k}"]
        start = time.perf_counter()
        jobs = [subprocess.Popen([*cmd, f"shard={i}", f"hydra.run.dir={tmp / f'run{k}_{i}'}"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for i in range(k)]
        for job in jobs:
            if job.wait() != 0:
                raise SystemExit(job.stderr.read().decode()[-2000:])
        seconds = time.perf_counter() - start
        images = sum(1 for p in out.glob("scenes_*/*/*/traj_*/*.png"))
        base = base or seconds
        digests.add(_digest(out))
        print(f"{k} shard job(s) at once: {images} images in {seconds:.1f} s = {images / seconds:.0f} img/s "
              f"(speed-up over 1 job {base / seconds:.2f}x; job start-up included)")
    print("the worlds are byte-identical" if len(digests) == 1 else "THE WORLDS DIFFER")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="small")
    parser.add_argument("--scenes", type=int, default=6,
                        help="scenes per run, spread over the size classes (0: the preset's own)")
    parser.add_argument("--resolution", type=int, default=None, help="override the preset's camera resolution")
    parser.add_argument("--shards", type=int, nargs="+", default=None,
                        help="shard counts to compare (jobs at once) instead of the worker comparison")
    args = parser.parse_args()
    overrides = [f"world={args.world}"]
    if args.scenes:
        per_class = {"small": args.scenes // 3, "medium": args.scenes - 2 * (args.scenes // 3),
                     "large": args.scenes // 3}
        overrides.append("world.scenes={" + ", ".join(f"{k}: {v}" for k, v in per_class.items()) + "}")
    if args.resolution:
        overrides.append(f"world.camera.resolution={args.resolution}")
    world = compose("generate", overrides).world
    print(f"world {args.world}: {OmegaConf.to_container(world.scenes)} scenes (+{world.val_scenes} val), "
          f"{world.camera.resolution} px, fov {world.camera.fov} deg")
    if args.shards:
        with tempfile.TemporaryDirectory() as tmp:
            shard_rates(overrides, args.shards, Path(tmp))
        return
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
