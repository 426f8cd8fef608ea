"""Where everything lives in a FloNa dataset root (DESIGN 1.3); the one place that knows the names.

    <root>/<scenes_dir>/{train,val,test}/<Scene>_<floor>/floorplan.png
    <root>/<scenes_dir>/{train,val,test}/<Scene>_<floor>/traj_<k>/traj_<k>.npy and 00000.png ...
    <root>/trav_maps/floor_shapes.npy                                  {<Scene>_<floor>: map side in px}
    <root>/trav_maps/<Scene>/map.png and floor_trav_test_0_modified.png                       (floor 0)
    <root>/trav_maps/<Scene>_<floor>/map.png and floor_trav_test_<floor>_modified.png         (floor >= 1)

That is the naming of the released data (which has only ``train`` and ``test``; generated worlds add ``val``): the map folder of floor 0 carries no floor suffix. Readers also
accept ``floor_trav_test_<floor>_modified_8bit.png`` (the name the authors' scripts ask for) and, for floor 0,
a ``<Scene>_0`` folder (worlds written in format 1, before flona followed the released naming).
Generated worlds add ``scene.json`` and ``test_episodes.json`` per scene and ``world.json`` at the root. Since
format 3 every evaluation pair of ``test_episodes.json`` has its expert trajectory ``traj_<k>/traj_<k>.npy``; the
pairs that are never trained on have no frames, and ``scene.json`` lists them under ``trajs_without_frames``.
A copy resized for training (``python -m flona.data.resize``) carries ``resized.json`` at its root instead of
``world.json``.
"""

from __future__ import annotations

import re
from pathlib import Path

SPLITS = ("train", "val", "test")  # folders; the released data has no val/ (flona.data.splits)
TRAV_MAPS_DIR = "trav_maps"
FLOOR_SHAPES_FILE = "floor_shapes.npy"
MAP_FILE = "map.png"
FLOOR_PLAN_FILE = "floorplan.png"
SCENE_META_FILE = "scene.json"
TEST_EPISODES_FILE = "test_episodes.json"
WORLD_FILE = "world.json"
STAGING_DIR = ".staging"  # scenes being written; renamed into place when complete
RESIZED_FILE = "resized.json"  # root of a resized copy: its source and image size
FRAMELESS_KEY = "trajs_without_frames"  # scene.json: ids of the trajectories that have no frames

_SCENE_NAME = re.compile(r"(?P<base>.+)_(?P<floor>\d+)")


def scenes_dir_name(num_scenes: int) -> str:
    """``scenes_117`` for the official data: the folder is named after the number of scenes."""
    return f"scenes_{num_scenes}"


def scene_floor(scene: str) -> tuple[str, int]:
    """``"Adrian_1"`` -> ``("Adrian", 1)``; ValueError for a name that is not ``<Scene>_<floor>``."""
    m = _SCENE_NAME.fullmatch(scene)
    if m is None:
        raise ValueError(f"scene name {scene!r} is not <Scene>_<floor> (such as Adrian_0)")
    return m.group("base"), int(m.group("floor"))


def scene_dir(root: Path, scenes_dir: str, split: str, scene: str) -> Path:
    return Path(root) / scenes_dir / split / scene


def maps_root(root: Path) -> Path:
    return Path(root) / TRAV_MAPS_DIR


def map_dir(root: Path, scene: str) -> Path:
    """The released name of the map folder of ``scene``: ``trav_maps/<Scene>`` for floor 0,
    ``trav_maps/<Scene>_<floor>`` above (what the writer writes)."""
    base, floor = scene_floor(scene)
    return maps_root(root) / (base if floor == 0 else scene)


def map_dir_candidates(root: Path, scene: str) -> list[Path]:
    """Folders that may hold the maps of ``scene``, in the order readers try them."""
    first = map_dir(root, scene)
    older = maps_root(root) / scene  # format-1 worlds named the floor-0 folder <Scene>_0 too
    return [first] if older == first else [first, older]


def trav_map_names(scene: str) -> tuple[str, str]:
    """Accepted traversability file names, in the order readers try them: the released
    ``floor_trav_test_<floor>_modified.png`` (what the writer writes), then ``..._modified_8bit.png``."""
    _, floor = scene_floor(scene)
    stem = f"floor_trav_test_{floor}_modified"
    return f"{stem}.png", f"{stem}_8bit.png"


def trav_map_file(scene: str) -> str:
    """The traversability file name the writer writes: the released one."""
    return trav_map_names(scene)[0]


def floor_shapes_path(root: Path) -> Path:
    return maps_root(root) / FLOOR_SHAPES_FILE


def traj_dir(scene_path: Path, k: int) -> Path:
    return Path(scene_path) / f"traj_{k}"


def traj_file(scene_path: Path, k: int) -> Path:
    return traj_dir(scene_path, k) / f"traj_{k}.npy"


def frame_name(i: int) -> str:
    return f"{i:05d}.png"
