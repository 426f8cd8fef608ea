"""Write one scene into the official layout without ever exposing a half-written scene.

Everything goes to ``<root>/.staging/<Scene>_<floor>/`` first; ``commit`` moves the maps into their
``trav_maps/`` folder (named as in the released data) and then renames the scene folder into
``<scenes_dir>/<split>/``. A scene folder therefore exists only once it is complete, which is what
resuming relies on.
"""

from __future__ import annotations

import io
import os
import shutil
from pathlib import Path

import numpy as np

from flona.data import layout as L
from flona.io import atomic_write_bytes, atomic_write_json, write_png


class SceneWriter:
    def __init__(self, root: Path, scenes_dir: str, split: str, name: str):
        self.root, self.scenes_dir, self.split, self.name = Path(root), scenes_dir, split, name
        self.staging = self.root / L.STAGING_DIR / name
        if self.staging.exists():  # left by an interrupted run
            shutil.rmtree(self.staging)
        (self.staging / "scene").mkdir(parents=True)
        (self.staging / "maps").mkdir()

    @property
    def final_dir(self) -> Path:
        return L.scene_dir(self.root, self.scenes_dir, self.split, self.name)

    def write_maps(self, floor_plan: np.ndarray, trav_map: np.ndarray) -> None:
        """(H, W) uint8 maps, 0 = wall / obstacle; the floor plan also goes next to the episodes. ``map.png`` and
        ``floorplan.png`` are written with three (equal) channels, as the released files are and as the authors'
        training code reads ``floorplan.png``; the traversability map stays grey."""
        plan_rgb = np.repeat(np.asarray(floor_plan)[..., None], 3, axis=2)
        write_png(self.staging / "maps" / L.MAP_FILE, plan_rgb)
        write_png(self.staging / "maps" / L.trav_map_file(self.name), trav_map)
        write_png(self.staging / "scene" / L.FLOOR_PLAN_FILE, plan_rgb)

    def write_episode(self, k: int, traj: np.ndarray, frames: list[np.ndarray]) -> int:
        """``traj_<k>/traj_<k>.npy`` ((T, 4) float64) and its T frames; returns the number of images."""
        if len(frames) != len(traj):
            raise ValueError(f"episode {k}: {len(frames)} frames for a trajectory of {len(traj)} poses")
        out = L.traj_dir(self.staging / "scene", k)
        out.mkdir()
        np.save(out / f"traj_{k}.npy", np.asarray(traj, np.float64))
        for i, image in enumerate(frames):
            write_png(out / L.frame_name(i), image)
        return len(frames)

    def write_trajectory(self, k: int, traj: np.ndarray) -> None:
        """``traj_<k>/traj_<k>.npy`` alone: the expert trajectory of an evaluation pair that is never trained on
        (no frames; the scene's ``scene.json`` lists it under ``trajs_without_frames``)."""
        out = L.traj_dir(self.staging / "scene", k)
        out.mkdir()
        np.save(out / f"traj_{k}.npy", np.asarray(traj, np.float64))

    def write_json(self, filename: str, obj) -> None:
        atomic_write_json(self.staging / "scene" / filename, obj)

    def commit(self) -> Path:
        """Maps first, then the scene folder in one rename: its existence marks the scene complete."""
        maps = L.map_dir(self.root, self.name)
        if maps.exists():
            shutil.rmtree(maps)
        maps.parent.mkdir(parents=True, exist_ok=True)
        os.replace(self.staging / "maps", maps)
        self.final_dir.parent.mkdir(parents=True, exist_ok=True)
        if self.final_dir.exists():
            shutil.rmtree(self.final_dir)
        os.replace(self.staging / "scene", self.final_dir)
        shutil.rmtree(self.staging, ignore_errors=True)  # empty now; the job that completes a world removes .staging/
        return self.final_dir


def is_complete(root: Path, scenes_dir: str, split: str, name: str) -> bool:
    maps = L.map_dir(root, name)
    return (L.scene_dir(root, scenes_dir, split, name).is_dir() and (maps / L.MAP_FILE).is_file()
            and (maps / L.trav_map_file(name)).is_file())


def floor_shapes_bytes(shapes: dict[str, int]) -> bytes:
    """The bytes of ``trav_maps/floor_shapes.npy`` for ``shapes`` (the same for the same shapes)."""
    buf = io.BytesIO()
    np.save(buf, np.array(dict(sorted(shapes.items())), dtype=object), allow_pickle=True)
    return buf.getvalue()


def write_floor_shapes(root: Path, shapes: dict[str, int]) -> bool:
    """``trav_maps/floor_shapes.npy``: a pickled {<Scene>_<floor>: map side in pixels}, as the official file.
    Written under a temporary name and renamed into place, and only when it would change (so a finished world
    is left untouched); returns whether it was written. Two jobs that write it at once write the same bytes."""
    path = L.floor_shapes_path(root)
    data = floor_shapes_bytes(shapes)
    if path.is_file() and path.read_bytes() == data:
        return False
    atomic_write_bytes(path, data)
    return True
