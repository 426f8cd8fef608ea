"""``python -m flona.data.validate ROOT [--quick]``: list every problem of a dataset, file by file."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from flona.data import layout as L
from flona.data.reader import DatasetError, FloNaDataset, read_trajectory
from flona.io import read_image
from flona.map_frame import MapFrame

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class Problem:
    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def _image(path: Path, quick: bool, grey: bool = False) -> tuple[np.ndarray | None, Problem | None]:
    """Decode ``path`` (or, with ``quick``, only check the PNG signature)."""
    try:
        if quick:
            with open(path, "rb") as f:
                if f.read(8) != PNG_SIGNATURE:
                    raise ValueError("not a PNG file")
            return None, None
        return read_image(path, grey=grey), None
    except (OSError, ValueError) as exc:
        return None, Problem(path, f"unreadable image ({exc})")


def _check_maps(ds: FloNaDataset, name: str) -> tuple[list[Problem], np.ndarray | None, MapFrame | None]:
    try:
        folder = ds.map_dir(name)
    except DatasetError as exc:
        return [Problem(ds.maps_root, str(exc))], None, None
    problems = []
    map_path = folder / L.MAP_FILE
    if not map_path.is_file():
        problems.append(Problem(folder, f"no floor plan {L.MAP_FILE} for scene {name}"))
        plan = None
    else:
        plan, p = _image(map_path, False, grey=True)
        problems += [p] if p else []
    try:
        trav_path = ds.trav_map_path(name)
    except DatasetError:
        names = " or ".join(L.trav_map_names(name))
        return problems + [Problem(folder, f"no traversability map for scene {name} (expected {names})")], None, None
    trav, p = _image(trav_path, False, grey=True)
    if p:
        return problems + [p], None, None
    if plan is not None and plan.shape != trav.shape:
        problems.append(Problem(trav_path, f"size {trav.shape} differs from map.png {plan.shape}"))
    meta = ds.scene_meta(name) or {}
    return problems, trav, MapFrame(trav.shape[0], trav.shape[1], float(meta.get("resolution", 0.01)))


def _check_trajectory(ds: FloNaDataset, name: str, k: int, trav, frame, quick: bool) -> list[Problem]:
    path = ds.trajectory_path(name, k)
    try:
        traj = read_trajectory(path)
    except DatasetError as exc:
        return [Problem(path, str(exc).replace(f" {path}", "", 1))]
    problems = []
    frames = ds.frame_paths(name, k)
    if len(frames) != len(traj):
        problems.append(Problem(path.parent, f"{len(frames)} frames for a trajectory of {len(traj)} poses"))
    for i, fp in enumerate(frames):
        if fp.name != L.frame_name(i):
            problems.append(Problem(fp, f"frame names are not consecutive: expected {L.frame_name(i)}"))
            break
    for fp in frames:
        _, p = _image(fp, quick)
        if p:
            problems.append(p)
    if trav is not None:
        inside = frame.contains(traj[:, :2])
        rows, cols = frame.world_to_index(traj[:, :2])
        rows, cols = np.clip(rows, 0, frame.height - 1), np.clip(cols, 0, frame.width - 1)
        blocked = int((~inside | (trav[rows, cols] == 0)).sum())
        if blocked:
            problems.append(Problem(path, f"{blocked} of {len(traj)} points lie on obstacles of the "
                                          "traversability map (or off the map)"))
    return problems


def validate_dataset(root: str | Path, quick: bool = False, show_progress: bool = False) -> list[Problem]:
    """Every problem found under ``root``; an empty list means the dataset is sound.

    ``quick`` checks images by their PNG signature instead of decoding them.
    """
    root = Path(root)
    try:
        ds = FloNaDataset(root)
    except DatasetError as exc:
        return [Problem(root, str(exc))]
    problems: list[Problem] = []
    shapes_path = L.floor_shapes_path(root)
    has_maps = has_shapes = False
    try:
        ds.check_maps_root()
        has_maps = True
        has_shapes = ds.floor_shapes is not None  # reads the file; raises if it is missing or broken
    except DatasetError as exc:
        problems.append(Problem(ds.maps_root if not has_maps else shapes_path, str(exc)))
    scenes = ds.scenes()
    if not scenes:
        problems.append(Problem(root / ds.scenes_dir, "no scenes in train/ or test/"))
    for entry in tqdm(scenes, desc="validating", unit="scene", disable=not show_progress):
        side = None
        if has_shapes:
            try:
                side = ds.floor_shape(entry.name)
            except DatasetError as exc:
                problems.append(Problem(shapes_path, str(exc).replace(f" in {shapes_path}", "", 1)))
        map_problems, trav, frame = _check_maps(ds, entry.name) if has_maps else ([], None, None)
        problems += map_problems
        if side is not None and frame is not None and side != frame.width:
            problems.append(Problem(shapes_path, f"scene {entry.name}: side {side} px but "
                                                 f"its maps are {frame.width} px wide"))
        plan = entry.dir / L.FLOOR_PLAN_FILE
        if plan.exists():
            problems += [p for p in [_image(plan, quick, grey=True)[1]] if p]
        ids = ds.trajectory_ids(entry.name)
        if not ids:
            problems.append(Problem(entry.dir, "no trajectories (traj_<k>/)"))
        for k in ids:
            problems += _check_trajectory(ds, entry.name, k, trav, frame, quick)
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m flona.data.validate", description=__doc__.splitlines()[0])
    parser.add_argument("root", help="dataset root (holds scenes_<N>/ and trav_maps/)")
    parser.add_argument("--quick", action="store_true", help="check image signatures instead of decoding them")
    args = parser.parse_args(argv)
    problems = validate_dataset(args.root, quick=args.quick, show_progress=sys.stderr.isatty())
    for p in problems:
        print(p)
    if problems:
        print(f"{len(problems)} problem(s) found in {args.root}")
        return 1
    print(f"no problems found in {args.root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
