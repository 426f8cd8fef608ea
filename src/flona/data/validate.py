"""``python -m flona.data.validate ROOT [--quick]``: list every problem of a dataset, file by file."""

from __future__ import annotations

import argparse
import os
import struct
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from flona.data import layout as L
from flona.data.reader import DatasetError, FloNaDataset, read_trajectory
from flona.errors import entry_point
from flona.io import read_image
from flona.map_frame import MapFrame

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_END = b"IEND\xaeB`\x82"  # the last chunk's type and CRC: a PNG cut short lacks them
COLOUR_TYPES = {0: "grey", 2: "RGB", 3: "palette", 4: "grey+alpha", 6: "RGBA"}


@dataclass(frozen=True)
class Problem:
    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


@dataclass(frozen=True)
class PngHeader:
    """Size and colour mode of a PNG as its IHDR chunk states them."""

    width: int
    height: int
    bit_depth: int
    colour_type: int

    def __str__(self) -> str:
        mode = COLOUR_TYPES.get(self.colour_type, f"colour type {self.colour_type}")
        return f"{self.width}x{self.height} {mode} {self.bit_depth}-bit"


def png_header(path: Path) -> PngHeader:
    """The header of the PNG at ``path``, after checking its signature and that it is not cut short
    (reads 33 bytes at the start and 8 at the end); ValueError if it is not a whole PNG."""
    with open(path, "rb") as f:
        head = f.read(33)
        f.seek(max(os.fstat(f.fileno()).st_size - 8, 0))
        tail = f.read(8)
    if head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise ValueError("not a PNG file")
    if tail != PNG_END:
        raise ValueError("cut short: no IEND chunk at the end")
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    return PngHeader(width, height, depth, colour)


def _unreadable(path: Path, exc: Exception) -> Problem:
    reason = str(exc).replace(f": {path}", "")
    return Problem(path, reason if reason.startswith("unreadable") else f"unreadable image ({reason})")


def _map(path: Path) -> tuple[np.ndarray | None, Problem | None]:
    """The (H, W) uint8 map image at ``path``, decoded, or the problem that stops it."""
    try:
        return read_image(path, grey=True), None
    except (OSError, ValueError) as exc:
        return None, _unreadable(path, exc)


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
        plan, p = _map(map_path)
        problems += [p] if p else []
    try:
        trav_path = ds.trav_map_path(name)
    except DatasetError:
        names = " or ".join(L.trav_map_names(name))
        return problems + [Problem(folder, f"no traversability map for scene {name} (expected {names})")], None, None
    trav, p = _map(trav_path)
    if p:
        return problems + [p], None, None
    if plan is not None and plan.shape != trav.shape:
        problems.append(Problem(trav_path, f"size {trav.shape} differs from map.png {plan.shape}"))
    meta = ds.scene_meta(name) or {}
    return problems, trav, MapFrame(trav.shape[0], trav.shape[1], float(meta.get("resolution", 0.01)))


def _names(names: list[str]) -> str:
    return ", ".join(names[:3]) + (" ..." if len(names) > 3 else "")


def _check_frames(ds: FloNaDataset, name: str, k: int, poses: int, quick: bool,
                  headers: list[tuple[Path, PngHeader]]) -> list[Problem]:
    """Trajectory ``k`` needs one readable frame per pose, named 00000.png on; their headers go to ``headers``."""
    folder = L.traj_dir(ds.scene(name).dir, k)
    present = {fp.name: fp for fp in ds.frame_paths(name, k)}
    expected = [L.frame_name(i) for i in range(poses)]
    problems = []
    missing = [n for n in expected if n not in present]
    if missing:
        problems.append(Problem(folder, f"{len(missing)} of the trajectory's {poses} frames missing: "
                                        f"{_names(missing)}"))
    extra = sorted(set(present) - set(expected))
    if extra:
        problems.append(Problem(folder, f"{len(extra)} frame(s) beyond the trajectory's {poses} poses: "
                                        f"{_names(extra)}"))
    for n in expected:
        if n in present:
            try:
                header = png_header(present[n])
                if not quick:
                    read_image(present[n])
            except (OSError, ValueError) as exc:
                problems.append(_unreadable(present[n], exc))
            else:
                headers.append((present[n], header))
    return problems


def _check_trajectory(ds: FloNaDataset, name: str, k: int, trav, frame, quick: bool, frames: bool,
                      headers: list[tuple[Path, PngHeader]]) -> list[Problem]:
    path = ds.trajectory_path(name, k)
    try:
        traj = read_trajectory(path)
    except DatasetError as exc:
        return [Problem(path, str(exc).replace(f" {path}", "", 1))]
    problems = _check_frames(ds, name, k, len(traj), quick, headers) if frames else []
    if trav is not None:
        inside = frame.contains(traj[:, :2])
        rows, cols = frame.world_to_index(traj[:, :2])
        rows, cols = np.clip(rows, 0, frame.height - 1), np.clip(cols, 0, frame.width - 1)
        blocked = int((~inside | (trav[rows, cols] == 0)).sum())
        if blocked:
            problems.append(Problem(path, f"{blocked} of {len(traj)} points lie on obstacles of the "
                                          "traversability map (or off the map)"))
    return problems


def _odd_frames(headers: list[tuple[Path, PngHeader]]) -> list[Problem]:
    """Frames whose size or colour mode differs from most frames', one problem per trajectory."""
    if not headers:
        return []
    usual = Counter(h for _, h in headers).most_common(1)[0][0]
    odd: dict[tuple[Path, PngHeader], list[Path]] = {}
    for path, header in headers:
        if header != usual:
            odd.setdefault((path.parent, header), []).append(path)
    return [Problem(paths[0], f"{len(paths)} frame(s) of {folder.name} are {header}, the dataset's frames are "
                              f"{usual}: {_names([p.name for p in paths])}")
            for (folder, header), paths in odd.items()]


def validate_dataset(root: str | Path, quick: bool = False, show_progress: bool = False,
                     splits: Sequence[str] | None = None, frames: bool = True,
                     floor_shapes: bool = True) -> list[Problem]:
    """Every problem found under ``root``; an empty list means the dataset is sound.

    ``quick`` reads the images' PNG headers (signature, size, colour mode, complete file) instead of decoding
    them (maps are always decoded); ``splits`` limits the check to those splits' scenes and reports a split
    without episodes; ``frames=False`` skips the frames, ``floor_shapes=False`` ``trav_maps/floor_shapes.npy``.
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
        # reads the file; raises if it is missing or broken
        has_shapes = floor_shapes and ds.floor_shapes is not None
    except DatasetError as exc:
        problems.append(Problem(ds.maps_root if not has_maps else shapes_path, str(exc)))
    scenes = [s for split in (splits or L.SPLITS) for s in ds.scenes(split)]
    if not scenes and splits is None:
        problems.append(Problem(root / ds.scenes_dir, "no scenes in train/ or test/"))
    for split in splits or ():
        if not any(_episode_ids(ds, s.name)[0] for s in ds.scenes(split)):
            problems.append(Problem(root / ds.scenes_dir / split, f"the {split} split has no episodes"))
    headers: list[tuple[Path, PngHeader]] = []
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
            problems += [p for p in [_map(plan)[1]] if p]
        ids, frameless, p = _episode_ids(ds, entry.name)
        problems += [p] if p else []
        if not ids:
            problems.append(Problem(entry.dir, "no trajectories (traj_<k>/)"))
        for k in ids:
            problems += _check_trajectory(ds, entry.name, k, trav, frame, quick, frames, headers)
        for k in sorted(frameless):
            problems += _check_frameless(ds, entry.name, k, trav, frame)
        problems += _check_pairs(ds, entry.name)
    return problems + _odd_frames(headers)


def _episode_ids(ds: FloNaDataset, name: str) -> tuple[list[int], frozenset[int], Problem | None]:
    """(ids of the trajectories with frames, ids of those without, the problem reading them or None)."""
    try:
        return ds.trajectory_ids(name), ds.frameless_ids(name), None
    except DatasetError as exc:  # an unreadable scene.json: every trajectory is taken to have frames
        return ds.trajectory_ids(name, frameless=True), frozenset(), Problem(ds.scene(name).dir, str(exc))


def _check_frameless(ds: FloNaDataset, name: str, k: int, trav, frame) -> list[Problem]:
    """A trajectory that ``scene.json`` lists as having no frames: its file is checked, and frames are not there."""
    folder = L.traj_dir(ds.scene(name).dir, k)
    if not folder.is_dir():
        return [Problem(folder, f"listed in {L.SCENE_META_FILE} ({L.FRAMELESS_KEY}) but missing")]
    problems = _check_trajectory(ds, name, k, trav, frame, quick=True, frames=False, headers=[])
    present = ds.frame_paths(name, k)
    if present:
        problems.append(Problem(folder, f"{len(present)} frame(s) in a trajectory that {L.SCENE_META_FILE} lists "
                                        f"as having none ({L.FRAMELESS_KEY})"))
    return problems


def _check_pairs(ds: FloNaDataset, name: str) -> list[Problem]:
    """Every evaluation pair of ``test_episodes.json`` has the expert trajectory evaluation reads: its
    ``traj_<k>/traj_<k>.npy`` (format 3), or an ``expert_path`` in the pair (format 2)."""
    path = ds.scene(name).dir / L.TEST_EPISODES_FILE
    try:
        pairs = ds.test_episodes(name)
    except DatasetError as exc:
        return [Problem(path, str(exc).replace(f" {path}", "", 1))]
    if pairs is None:
        return []
    if not isinstance(pairs, list):
        return [Problem(path, f"expected a list of start/goal pairs, got {type(pairs).__name__}")]
    problems = []
    for i, pair in enumerate(pairs):
        k = pair.get("traj") if isinstance(pair, dict) else None
        if not isinstance(k, int) or isinstance(k, bool):
            problems.append(Problem(path, f"pair {i}: no trajectory id (\"traj\": <k>)"))
        elif "expert_path" not in pair and not ds.trajectory_path(name, k).is_file():
            problems.append(Problem(path, f"pair {i}: no trajectory file {L.traj_file(Path(), k)} for its expert "
                                          "way (evaluation reads it)"))
    return problems


@entry_point
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m flona.data.validate", description=__doc__.splitlines()[0])
    parser.add_argument("root", help="dataset root (holds scenes_<N>/ and trav_maps/)")
    parser.add_argument("--quick", action="store_true", help="read image headers instead of decoding the frames")
    args = parser.parse_args(argv)
    if not Path(args.root).is_dir():
        raise DatasetError(f"dataset root {args.root} is a file, not a folder (the folder that holds scenes_<N>/ and "
                           "trav_maps/)" if Path(args.root).exists() else f"dataset root not found: {args.root}")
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
