"""Throughput of the training copy (``python -m flona.data.resize``) per number of worker processes.

    python benchmarks/resize_throughput.py [--root data/small] [--size 32] [--workers 1 2]

Without ``--root`` a tiny world (``world=tiny``, 64 px frames) is generated in a temporary folder first. For each
worker count, a fresh copy is made and the frames resized per second printed (reading the PNG, centre crop,
resize, encoding and writing the PNG; links for the rest), with the speed-up over the first count.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from flona.config import compose
from flona.data.generation import generate_world
from flona.data.resize import resize_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=None, help="dataset to copy (default: a tiny world made first)")
    parser.add_argument("--size", type=int, default=32)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.root) if args.root else Path(tmp) / "tiny"
        if args.root is None:
            generate_world(root, compose("generate", ["world=tiny"]).world, seed=0, workers=2, show_progress=False)
        base = None
        for i, w in enumerate(args.workers):
            s = resize_dataset(root, Path(tmp) / f"copy_{i}_w{w}", args.size, workers=w, show_progress=False)
            rate = s["images"] / s["seconds"]
            base = base or rate
            print(f"resize to {args.size} px, {w} worker(s): {s['images']} images of {s['trajectories']} trajectories "
                  f"in {s['seconds']:.1f} s = {rate:.0f} img/s ({rate / base:.2f}x)")


if __name__ == "__main__":
    main()
