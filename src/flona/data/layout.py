"""Where everything lives in a FloNa dataset root (DESIGN 1.3); the one place that knows the names.

    <root>/<scenes_dir>/{train,test}/<Scene>/floorplan.png
    <root>/<scenes_dir>/{train,test}/<Scene>/traj_<k>/traj_<k>.npy and 00000.png ...
    <root>/trav_maps/floor_shapes.npy
    <root>/trav_maps/<Scene>/map.png and floor_trav_test_0_modified_8bit.png

Generated worlds add ``scene.json`` and ``test_episodes.json`` per scene and ``world.json`` at the root.
"""

from __future__ import annotations

from pathlib import Path

SPLITS = ("train", "test")
TRAV_MAPS_DIR = "trav_maps"
FLOOR_SHAPES_FILE = "floor_shapes.npy"
MAP_FILE = "map.png"
TRAV_MAP_FILE = "floor_trav_test_0_modified_8bit.png"
FLOOR_PLAN_FILE = "floorplan.png"
SCENE_META_FILE = "scene.json"
TEST_EPISODES_FILE = "test_episodes.json"
WORLD_FILE = "world.json"
STAGING_DIR = ".staging"  # scenes being written; renamed into place when complete


def scenes_dir_name(num_scenes: int) -> str:
    """``scenes_117`` for the official data: the folder is named after the number of scenes."""
    return f"scenes_{num_scenes}"


def scene_dir(root: Path, scenes_dir: str, split: str, scene: str) -> Path:
    return Path(root) / scenes_dir / split / scene


def map_dir(root: Path, scene: str) -> Path:
    return Path(root) / TRAV_MAPS_DIR / scene


def floor_shapes_path(root: Path) -> Path:
    return Path(root) / TRAV_MAPS_DIR / FLOOR_SHAPES_FILE


def traj_dir(scene_path: Path, k: int) -> Path:
    return Path(scene_path) / f"traj_{k}"


def traj_file(scene_path: Path, k: int) -> Path:
    return traj_dir(scene_path, k) / f"traj_{k}.npy"


def frame_name(i: int) -> str:
    return f"{i:05d}.png"
