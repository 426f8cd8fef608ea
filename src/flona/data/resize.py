"""``python -m flona.data.resize ROOT --size 96 --out ROOT_96``: a copy of a dataset with small frames, for training.

The copy has the layout of ``ROOT`` (DESIGN 1.3), as the released ``datasets_96`` has that of ``datasets``:

- frames (``traj_<k>/00000.png`` ...) cropped to their centred square and resized to ``--size`` (INTER_AREA when
  shrinking), as the training loader prepares them, so a run with ``data.image_size`` equal to ``--size`` reads
  from the copy exactly the tensors it computes from the full-size frames;
- ``floorplan.png`` padded square and resized too (the released ``datasets_96`` keeps such a small one; flona's
  reader then takes the plan from ``trav_maps/``, see ``FloNaDataset.floor_plan``);
- everything else (maps, trajectories, ``scene.json``, ``test_episodes.json``) hard-linked (``--link symlink``:
  symbolic links, ``--link copy``: copies; hard links fall back to copies across file systems); ``world.json``
  stays behind (the copy is no world to resume), ``resized.json`` records its source and size instead.

Trajectories are resized in ``--workers`` processes, each written under ``<out>/.staging/`` and renamed into
place when whole, every other file under a temporary name: a run stopped at any point leaves no half-written
file, and the same command resumes it, skipping what is complete. ``trav_maps/floor_shapes.npy`` comes last, so
a copy that has it is complete. ``--shards K --shard i`` does the i-th of K slices of the trajectories (a job
array); whichever job finds every trajectory done when it ends completes the copy.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import re
import shutil
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from flona.data import layout as L
from flona.data.reader import DatasetError, FloNaDataset
from flona.errors import ConfigError, entry_point
from flona.io import atomic_write_bytes, create_exclusively, encode_png, is_temporary, read_image, remove_tree

RESIZE_FORMAT = 1
LINK_MODES = ("hard", "symlink", "copy")
_TRAJ_DIR = re.compile(r"traj_\d+")
_FRAME = re.compile(r"\d+\.png")


@dataclass(frozen=True)
class TrajectoryTask:
    source: Path  # traj_<k>/ of the dataset
    target: Path  # traj_<k>/ of the copy
    staging: Path  # <out>/.staging/
    size: int
    link: str


def _square(image: np.ndarray, crop: bool) -> np.ndarray:
    """The centred square of ``image`` (``crop``), or ``image`` padded white to one (floor plans)."""
    h, w = image.shape[:2]
    if crop:
        s = min(h, w)
        return image[(h - s) // 2:(h - s) // 2 + s, (w - s) // 2:(w - s) // 2 + s]
    s = max(h, w)
    pad = [((s - h) // 2, s - h - (s - h) // 2), ((s - w) // 2, s - w - (s - w) // 2)] + [(0, 0)] * (image.ndim - 2)
    return np.pad(image, pad, constant_values=255)


def resize_square(image: np.ndarray, size: int, crop: bool = True) -> np.ndarray:
    """``image`` made square (centre crop, or white padding with ``crop=False``) and resized to ``size``, as
    ``flona.data.transforms.prepare_image`` does before it normalises."""
    square = _square(image, crop)
    if square.shape[0] == size:
        return np.ascontiguousarray(square)
    interp = cv2.INTER_AREA if square.shape[0] > size else cv2.INTER_LINEAR
    return cv2.resize(square, (size, size), interpolation=interp)


def _place(source: Path, target: Path, link: str) -> None:
    """``target`` as a link to (or copy of) ``source``, made under a temporary name and renamed into place."""
    tmp = target.parent / f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        if link == "symlink":
            os.symlink(source.resolve(), tmp)
        elif link == "hard":
            try:
                os.link(source, tmp)
            except OSError:  # another file system, or links not allowed there
                shutil.copyfile(source, tmp)
        else:
            shutil.copyfile(source, tmp)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _copy_into(source: Path, target: Path, link: str, leave: tuple[Path, ...] = ()) -> None:
    """Every file under ``source`` but ``leave`` linked (or copied) to the same place under ``target``, skipping
    those there."""
    for path in sorted(source.rglob("*")):
        if path.is_file() and not is_temporary(path) and path not in leave:
            dest = target / path.relative_to(source)
            if not dest.exists():
                dest.parent.mkdir(parents=True, exist_ok=True)
                _place(path, dest, link)


def resize_trajectory(task: TrajectoryTask) -> int:
    """Resize the frames of one trajectory into the copy (the rest of its folder linked); returns the number of
    frames written (0 when the copy already had it)."""
    if task.target.is_dir():
        return 0
    work = task.staging / f"{task.source.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
    work.mkdir(parents=True)
    written = 0
    try:
        for path in sorted(task.source.iterdir()):
            if not path.is_file() or is_temporary(path):
                continue
            if _FRAME.fullmatch(path.name):
                (work / path.name).write_bytes(encode_png(resize_square(read_image(path), task.size)))
                written += 1
            else:
                _place(path, work / path.name, task.link)
        task.target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(work, task.target)
        except OSError:
            if not task.target.is_dir():
                raise
            # another job finished the same trajectory first: its copy is the same
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    return written


def _worker_init() -> None:
    cv2.setNumThreads(1)  # one image at a time per process: the processes are the parallelism


def _record(root: Path, size: int) -> dict:
    return {"format": RESIZE_FORMAT, "source": str(root.resolve()), "size": int(size)}


def _prepare_out(root: Path, out: Path, size: int) -> None:
    """Create ``out`` or check that it is a copy of ``root`` at ``size`` (so that resuming it is safe)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder: --out names the folder of the copy")
    if out.resolve() == root.resolve() or root.resolve() in out.resolve().parents:
        raise ConfigError(f"--out {out} lies in the dataset {root}: choose a folder beside it (such as {root}_96)")
    record = _record(root, size)
    marker = out / L.RESIZED_FILE
    data = (json.dumps(record, indent=1) + "\n").encode()
    while True:
        if marker.is_file():
            try:
                found = json.loads(marker.read_text())
            except ValueError:
                raise DatasetError(f"unreadable {marker}: remove {out} and run again") from None
            if found != record:
                raise ConfigError(f"{out} holds a copy of {found.get('source')} at {found.get('size')} px ({marker}), "
                                  f"not of {record['source']} at {size} px: choose another --out")
            return
        if out.is_dir() and any(not is_temporary(p) for p in out.iterdir()):
            if marker.is_file():  # another job created it meanwhile
                continue
            raise ConfigError(f"--out {out} is not empty and holds no {L.RESIZED_FILE}: refusing to write a copy "
                              "there (choose an empty or new folder)")
        out.mkdir(parents=True, exist_ok=True)
        if create_exclusively(marker, data):
            return


def _frame_size(ds: FloNaDataset) -> int | None:
    """The side of the dataset's frames (the first frame found), or None when it has none."""
    for entry in ds.scenes():
        for k in ds.trajectory_ids(entry.name):
            paths = ds.frame_paths(entry.name, k)
            if paths:
                h, w = read_image(paths[0]).shape[:2]
                return min(h, w)
    return None


def resize_dataset(root: str | Path, out: str | Path, size: int = 96, workers: int | None = None,
                   link: str = "hard", shards: int = 1, shard: int = 0, show_progress: bool = True) -> dict:
    """Write the copy of the dataset at ``root`` with frames of ``size`` px to ``out`` (module docstring); returns
    a summary: trajectories and images done now, seconds, whether the copy is complete."""
    from flona.data.generation import check_shards

    root, out = Path(root), Path(out)
    if not isinstance(size, int) or isinstance(size, bool) or size < 8:
        raise ConfigError(f"--size must be an integer >= 8 (pixels), got {size!r}")
    if link not in LINK_MODES:
        raise ConfigError(f"--link must be one of {LINK_MODES}, got {link!r}")
    shards, shard = check_shards(shards, shard)
    workers = max(1, os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    if root.exists() and not root.is_dir():
        raise DatasetError(f"dataset root {root} is a file, not a folder (the folder that holds scenes_<N>/ and "
                           "trav_maps/)")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder: --out names the folder of the copy")
    ds = FloNaDataset(root)
    ds.check_maps_root()
    frame = _frame_size(ds)
    if frame is not None and size > frame:
        raise ConfigError(f"--size {size} is larger than the frames of {root} ({frame} px): the copy is for smaller "
                          "frames")
    _prepare_out(root, out, size)
    staging = out / L.STAGING_DIR
    start = time.perf_counter()

    # the light part (links, floor plans), which every job does: each file is placed whole, the same by all
    _copy_into(ds.maps_root, L.maps_root(out), link, leave=(L.floor_shapes_path(root),))  # it comes last
    tasks: list[TrajectoryTask] = []
    for split_dir in sorted(p for p in (root / ds.scenes_dir).iterdir() if p.is_dir()):
        for path in sorted(split_dir.iterdir()):  # files beside the scenes (the authors' index caches)
            if path.is_file() and not is_temporary(path):
                dest = out / path.relative_to(root)
                if not dest.exists():
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    _place(path, dest, link)
    for entry in ds.scenes():
        scene_out = out / entry.dir.relative_to(root)
        scene_out.mkdir(parents=True, exist_ok=True)
        for path in sorted(entry.dir.iterdir()):
            dest = scene_out / path.name
            if path.is_dir() and _TRAJ_DIR.fullmatch(path.name):
                tasks.append(TrajectoryTask(path, dest, staging, size, link))
            elif path.is_dir():
                _copy_into(path, dest, link)
            elif is_temporary(path) or dest.exists():
                continue
            elif path.name == L.FLOOR_PLAN_FILE:
                atomic_write_bytes(dest, encode_png(resize_square(read_image(path), size, crop=False)))
            else:
                _place(path, dest, link)

    mine = tasks[shard::shards]
    todo = [t for t in mine if not t.target.is_dir()]
    images = 0
    desc = f"resizing to {size} px" + (f" (shard {shard}/{shards})" if shards > 1 else "")
    bar = tqdm(total=len(mine), initial=len(mine) - len(todo), unit="traj", desc=desc, disable=not show_progress)
    try:
        if workers == 1 or len(todo) <= 1:
            _worker_init()
            results = map(resize_trajectory, todo)
            pool = None
        else:
            # spawned, not forked: a fork of a process with OpenCV's (or torch's) threads can deadlock in the child
            pool = mp.get_context("spawn").Pool(min(workers, len(todo)), initializer=_worker_init)
            results = pool.imap_unordered(resize_trajectory, todo, chunksize=1)
        for n in results:
            images += n
            bar.update()
            bar.set_postfix(img_s=f"{images / max(time.perf_counter() - start, 1e-9):.0f}", refresh=False)
        if pool is not None:
            pool.close()
            pool.join()
    except BaseException:
        if pool is not None:
            pool.terminate()
        raise
    finally:
        bar.close()

    complete = all(t.target.is_dir() for t in tasks)
    if complete:  # the last file: its presence marks a complete copy
        shapes = L.floor_shapes_path(root)
        if shapes.is_file() and not L.floor_shapes_path(out).exists():
            _place(shapes, L.floor_shapes_path(out), link)
        if staging.exists():
            remove_tree(staging)
    return {"root": str(root), "out": str(out), "size": size, "trajectories": len(tasks), "done_now": len(todo),
            "images": images, "seconds": time.perf_counter() - start, "complete": complete,
            "complete_trajectories": sum(t.target.is_dir() for t in tasks), "shard": shard, "shards": shards}


@entry_point
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m flona.data.resize", description=__doc__.splitlines()[0])
    parser.add_argument("root", help="dataset root (holds scenes_<N>/ and trav_maps/)")
    parser.add_argument("--size", type=int, default=96, help="side of the resized frames in pixels (default 96)")
    parser.add_argument("--out", required=True, help="folder of the copy (such as <root>_96)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: one per CPU)")
    parser.add_argument("--link", choices=LINK_MODES, default="hard",
                        help="how files other than frames and floor plans reach the copy (default: hard links)")
    parser.add_argument("--shards", type=int, default=1, help="jobs that make the copy together (default 1)")
    parser.add_argument("--shard", type=int, default=0, help="this job's slice, 0 .. shards-1")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    s = resize_dataset(args.root, args.out, args.size, args.workers, args.link, args.shards, args.shard,
                       show_progress=not args.no_progress and sys.stderr.isatty())
    rate = s["images"] / max(s["seconds"], 1e-9)
    state = ("complete" if s["complete"] else f"{s['complete_trajectories']} of {s['trajectories']} trajectories "
             "done; the job that ends last completes it")
    print(f"copy of {s['root']} at {s['size']} px: {s['done_now']} trajectories ({s['images']} images) resized now "
          f"in {s['seconds']:.1f} s ({rate:.0f} img/s), at {s['out']}: {state}")
    if s["complete"]:
        print(f"check it with: python -m flona.data.validate {s['out']}; train on it with data.root={s['out']} "
              f"data.image_size={s['size']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
