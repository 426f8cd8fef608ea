"""Time of the pre-flight check a training run makes: the first time, then once remembered.

    python benchmarks/preflight_time.py [ROOT] [--splits train test]

Runs ``flona.data.preflight.preflight`` on the dataset at ROOT (default ``data/small``, the default world)
with an empty cache dir, then again, and prints both times and the files covered. The first time depends
on whether the frames are in the page cache; the second is the walk over the folders that finds the
dataset unchanged. Target on a 2-core CPU: under 10 s once remembered for the default world.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from flona.data.preflight import dataset_signature, preflight
from flona.data.reader import FloNaDataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", default="data/small", help="dataset root")
    parser.add_argument("--splits", nargs="+", default=["train", "test"], help="the splits a run reads")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        os.environ["FLONA_CACHE_DIR"] = cache
        times = []
        for _ in range(2):
            start = time.perf_counter()
            preflight(args.root, args.splits)
            times.append(time.perf_counter() - start)
        files = dataset_signature(FloNaDataset(args.root), args.splits)[1]
    print(f"{args.root} ({', '.join(args.splits)}; {files} files): first check {times[0]:.1f} s, "
          f"remembered {times[1]:.1f} s")


if __name__ == "__main__":
    main()
