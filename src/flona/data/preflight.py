"""The pre-flight check: the quick validator over the part of a dataset a run reads, before the run starts.

``preflight(root, splits)`` validates the scenes of ``splits`` (maps decoded, trajectories, and with
``frames`` every frame's PNG header: present, whole, of the dataset's size and colour mode) and raises a
``DatasetError`` listing the problems. A check that passed is remembered under the user's cache dir
(``$FLONA_CACHE_DIR``, else ``$XDG_CACHE_HOME/flona``, else ``~/.cache/flona``; never inside the dataset)
by a signature of the names, sizes and modification times of the files it covers (the scenes of the splits
and every map), so an unchanged dataset costs one walk over its folders. ``data.check=false`` skips it.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from flona.data import layout as L
from flona.data.reader import DatasetError, FloNaDataset
from flona.data.validate import validate_dataset
from flona.io import atomic_write_json

CHECK_VERSION = 1  # raise it when the check learns to find more, so that earlier passes are not trusted
SHOWN_PROBLEMS = 20  # problems listed in the error; the validator lists them all


def cache_dir() -> Path:
    """``$FLONA_CACHE_DIR``, else ``$XDG_CACHE_HOME/flona``, else ``~/.cache/flona``."""
    if os.environ.get("FLONA_CACHE_DIR"):
        return Path(os.environ["FLONA_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flona"


def _walk(folder: str, root: str, out: list[str]) -> None:
    """Append ``relative path, size, mtime_ns`` of every file under ``folder`` to ``out``."""
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return
    for entry in entries:
        if entry.is_dir():
            _walk(entry.path, root, out)
        else:
            st = entry.stat()
            out.append(f"{os.path.relpath(entry.path, root)}\t{st.st_size}\t{st.st_mtime_ns}")


def dataset_signature(ds: FloNaDataset, splits: Sequence[str]) -> tuple[str, int]:
    """(SHA-1 hex digest, number of files) over the files of the ``splits`` scenes and of ``trav_maps/``."""
    root = str(ds.root)
    lines = sorted(os.listdir(root))
    entries = len(lines)
    _walk(str(ds.root / L.TRAV_MAPS_DIR), root, lines)
    for split in splits:
        for entry in ds.scenes(split):
            _walk(str(entry.dir), root, lines)
    return hashlib.sha1("\n".join(lines).encode()).hexdigest(), len(lines) - entries


def _record_path(root: Path, splits: Sequence[str], frames: bool) -> Path:
    what = json.dumps([str(root.resolve()), splits, frames, CHECK_VERSION])
    return cache_dir() / "preflight" / f"{hashlib.sha1(what.encode()).hexdigest()}.json"


def _failure(root: Path, problems: list) -> str:
    shown = [f"  {p}" for p in problems[:SHOWN_PROBLEMS]]
    if len(problems) > SHOWN_PROBLEMS:
        shown.append(f"  ... and {len(problems) - SHOWN_PROBLEMS} more")
    return (f"the dataset at {root} fails the pre-flight check, {len(problems)} problem(s) in what this run "
            "reads:\n" + "\n".join(shown) + f"\nrepair or regenerate these files (python -m flona.data.validate "
            f"{root} lists every problem of the dataset), or skip the check with data.check=false")


def preflight(root: str | Path, splits: Sequence[str], frames: bool = True) -> None:
    """Check the ``splits`` scenes of the dataset at ``root`` (and their frames if ``frames``) before a run
    reads them; raises a ``DatasetError`` listing the problems. Prints one line (and a note on what the
    check found but flona does not need); the dataset is never written to."""
    start = time.perf_counter()
    ds = FloNaDataset(root)
    root, splits = ds.root, sorted(set(splits))
    signature, files = dataset_signature(ds, splits)
    record = _record_path(root, splits, frames)
    notes = []
    if not L.floor_shapes_path(root).is_file():
        notes.append(f"note: {L.floor_shapes_path(root)} is missing; the official layout has it, but no flona run "
                     "reads it")
    try:
        cached = json.loads(record.read_text()).get("signature") == signature
    except (OSError, ValueError):
        cached = False
    if not cached:
        problems = validate_dataset(root, quick=True, splits=splits, frames=frames, floor_shapes=False,
                                    show_progress=sys.stderr.isatty())
        if problems:
            raise DatasetError(_failure(root, problems))
        try:
            atomic_write_json(record, {"root": str(root), "splits": splits, "frames": frames, "signature": signature})
        except OSError:  # a read-only cache dir costs the next run a full check, nothing else
            pass
    for note in notes:
        print(note)
    state = "unchanged since it passed" if cached else "passed"
    print(f"pre-flight check of {root} ({', '.join(splits)}; {files} files): {state} in "
          f"{time.perf_counter() - start:.1f} s")
