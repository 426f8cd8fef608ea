"""Speed of the localizer's geometry on generated scenes: ray-table build, single-frame matching, matching of
fused frames, filter step.

    python benchmarks/localization_speed.py [--seeds 2] [--fov 45 90] [--orientations 72] [--fuse 6] [--repeats 20]
                                           [--matching l1|bins]

For each generated scene (every size class, ``--seeds`` seeds) prints its size, the valid table cells,
the table build time (distance transform + ray casting, no cache) and the median milliseconds of a
single-frame localization, of ``--fuse`` frames matched together (``TableMatcher.localize_fused``) and of a
histogram-filter step (motion + likelihood + normalisation) per fov; ``--matching bins`` matches each column's
depth-bin distribution (``model.matching=bins``: 128 bins, a Gaussian of two bins spread round the exact depth)
instead of its depth.
Targets on a 2-core CPU: build < 2 s for a ~10 x 10 m scene, localization and filter step < 50 ms.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from flona.config import compose, to_dataclass
from flona.localization import DepthBins, HistogramFilter, RayCaster, TableMatcher, build_table, floorplan_depths
from flona.scenes import FurnitureConfig, LayoutConfig, floor_plan, generate_scene, map_frame_for
from flona.scenes.layout import SIZE_CLASSES


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def observed_bins(bins: DepthBins, depths: np.ndarray) -> np.ndarray:
    """(N, K) bin probabilities: a Gaussian in the bins' spacing, two bins wide, round each of the (N,) depths."""
    at = bins.soft_labels(torch.from_numpy(depths).double()).numpy().argmax(-1)
    probs = np.exp(-0.5 * ((np.arange(len(bins))[None] - at[:, None]) / 2.0) ** 2)
    return probs / probs.sum(-1, keepdims=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="small", help="world preset whose layout settings are used")
    parser.add_argument("--seeds", type=int, default=2, help="scenes per size class")
    parser.add_argument("--fov", type=float, nargs="+", default=[45.0, 90.0], help="degrees")
    parser.add_argument("--columns", type=int, default=40)
    parser.add_argument("--orientations", type=int, default=72, help="table orientations (data.table_orientations)")
    parser.add_argument("--spacing", type=float, default=5.0, help="degrees between matched rays (model.ray_spacing)")
    parser.add_argument("--fuse", type=int, default=6, help="frames matched together (localization.fuse_frames)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--matching", choices=("l1", "bins"), default="l1", help="model.matching")
    args = parser.parse_args()
    bins = DepthBins()
    world = compose("generate", [f"world={args.world}"]).world
    layout = to_dataclass(LayoutConfig, world.layout, "world.layout")
    furniture = to_dataclass(FurnitureConfig, world.furniture, "world.furniture")
    rng = np.random.default_rng(0)
    print(f"{'scene':<16} {'size m':>11} {'cells':>6} {'build s':>8} " +
          " ".join(f"{f'single@{f:g}':>10} {f'fused@{f:g}':>10} {f'filter@{f:g}':>10}" for f in args.fov) + "  (ms)")
    for size_class in SIZE_CLASSES:
        for seed in range(args.seeds):
            scene = generate_scene(f"{size_class}_{seed}", size_class, seed, layout, furniture)
            frame = map_frame_for(scene)
            plan = floor_plan(scene, frame)
            t = time.perf_counter()
            table = build_table(plan, frame, n_orientations=args.orientations)
            build = time.perf_counter() - t
            caster = RayCaster(plan, frame, max_range=20.0)
            fp = scene.layout.footprint
            row = f"{scene.name:<16} {fp.width:5.1f}x{fp.height:<5.1f} {int(table.valid.sum()):>6} {build:>8.2f} "
            for fov in args.fov:
                matcher = TableMatcher(table, fov, args.columns, args.spacing, bin_edges=bins.edges)
                pose = np.array([[rng.uniform(fp.x0 + 0.5, fp.x1 - 0.5), rng.uniform(fp.y0 + 0.5, fp.y1 - 0.5),
                                  rng.uniform(-np.pi, np.pi)]])
                depths = floorplan_depths(caster, pose, args.columns, fov)[0]
                if args.matching == "bins":
                    depths = observed_bins(bins, depths)
                matcher.localize(depths)  # first call gathers the table windows for this fov
                single = median_ms(lambda: matcher.localize(depths), args.repeats)
                frames = np.repeat(depths[None], args.fuse, 0)
                relative = np.column_stack([-0.54 * np.arange(args.fuse), np.zeros((args.fuse, 2))])  # 0.54 m apart
                fused = median_ms(lambda: matcher.localize_fused(frames, relative), args.repeats)
                filt = HistogramFilter(matcher)
                step = median_ms(lambda: filt.step(depths, (0.045, 0.0, 0.02)), args.repeats)
                row += f"{single:>10.1f} {fused:>10.1f} {step:>10.1f} "
            print(row)


if __name__ == "__main__":
    main()
