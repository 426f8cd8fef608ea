"""Ways to break a private copy of a generated world, for the validator, the pre-flight check and the
commands. Each takes a ``World`` and returns (name of the culprit file or folder, what the validator says)."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from flona.data.reader import FloNaDataset, SceneEntry
from flona.io import read_image, write_png


class World(NamedTuple):
    root: Path
    ds: FloNaDataset
    scene: SceneEntry  # the first train scene, the one broken
    traj: Path  # its traj_0/


def copy_world(source: Path, root: Path) -> World:
    shutil.copytree(source, root)
    ds = FloNaDataset(root)
    scene = ds.scenes("train")[0]
    return World(root, ds, scene, scene.dir / "traj_0")


def snapshot(root: Path) -> dict[str, str]:
    """{relative path: SHA-1 of the content} of every file under ``root``."""
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(Path(root).rglob("*")) if p.is_file()}


def corrupt_image(w: World):
    (w.traj / "00001.png").write_bytes(b"not a png")
    return "00001.png", "unreadable image"


def truncated_frame(w: World):
    frame = w.traj / "00002.png"
    frame.write_bytes(frame.read_bytes()[:-30])
    return "00002.png", "cut short"


def frame_size(w: World):
    image = read_image(w.traj / "00003.png")
    write_png(w.traj / "00003.png", cv2.resize(image, (image.shape[1] + 8, image.shape[0] + 8)))
    return "00003.png", "the dataset's frames are"


def frame_mode(w: World):
    write_png(w.traj / "00003.png", read_image(w.traj / "00003.png", grey=True))
    return "00003.png", "grey 8-bit"


def wrong_shape(w: World):
    np.save(w.traj / "traj_0.npy", np.zeros((5, 3)))
    return "traj_0.npy", "expected (T, 4)"


def nan(w: World):
    traj = np.load(w.traj / "traj_0.npy")
    traj[2, 1] = np.nan
    np.save(w.traj / "traj_0.npy", traj)
    return "traj_0.npy", "NaN"


def truncated(w: World):
    data = (w.traj / "traj_0.npy").read_bytes()
    (w.traj / "traj_0.npy").write_bytes(data[:40])
    return "traj_0.npy", "unreadable trajectory"


def missing_frame(w: World):
    frame = w.traj / "00004.png"
    frame.unlink()
    return "traj_0", "frames missing: 00004.png"


def on_obstacle(w: World):
    traj = np.load(w.traj / "traj_0.npy")
    traj[5, :2] = [100.0, 100.0]  # far off the map
    np.save(w.traj / "traj_0.npy", traj)
    return "traj_0.npy", "lie on obstacles"


def map_size(w: World):
    trav = w.ds.trav_map_path(w.scene.name)
    write_png(trav, w.ds.trav_map(w.scene.name)[:-10])
    return trav.name, "differs from map.png"


def truncated_plan(w: World):
    plan = w.scene.dir / "floorplan.png"
    plan.write_bytes(plan.read_bytes()[:200])
    return plan.name, "unreadable image"


def no_trav_map(w: World):
    trav = w.ds.trav_map_path(w.scene.name)
    trav.unlink()
    return trav.parent.name, "no traversability map"  # the scene's map folder


def no_map_folder(w: World):
    shutil.rmtree(w.ds.map_dir(w.scene.name))
    return "trav_maps", f"no map folder for scene {w.scene.name}"


def no_episodes(w: World):
    for folder in w.scene.dir.glob("traj_*"):
        shutil.rmtree(folder)
    return w.scene.name, "no trajectories"


def floor_shapes_entry(w: World):
    shapes = dict(w.ds.floor_shapes)
    del shapes[w.scene.name]
    np.save(w.root / "trav_maps" / "floor_shapes.npy", np.array(shapes, dtype=object), allow_pickle=True)
    return "floor_shapes.npy", f"no entry for scene {w.scene.name}"


def empty_split(w: World):
    """Only a problem for a run that reads the val split (the validator given ``splits``): its scenes are
    there, their episodes are not."""
    for entry in w.ds.scenes("val"):
        for traj in entry.dir.glob("traj_*"):
            shutil.rmtree(traj)
    return "val", "the val split has no episodes"


# Every problem a training run's pre-flight check must stop (floor_shapes.npy is not read by any run).
READ_BY_TRAINING = [corrupt_image, truncated_frame, frame_size, frame_mode, wrong_shape, nan, truncated,
                    missing_frame, on_obstacle, map_size, truncated_plan, no_trav_map, no_episodes, empty_split]
