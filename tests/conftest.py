from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from flona.config import compose, to_dataclass
from flona.data.generation import generate_world
from flona.io import write_png
from flona.scenes import FurnitureConfig, LayoutConfig

# A world small enough to build in a few seconds: one small and one medium scene, few episodes.
MICRO_WORLD = ["world=tiny", "world.scenes={small: 1, medium: 1, large: 0}",
               "world.episodes_per_scene={small: 2, medium: 3, large: 3}", "world.camera.resolution=32"]


def world_cfg(overrides=()):
    return compose("generate", [*MICRO_WORLD, *overrides]).world


@pytest.fixture(scope="session")
def base_world():
    return compose("generate", ["world=small"]).world


@pytest.fixture(scope="session")
def layout_cfg(base_world):
    return to_dataclass(LayoutConfig, base_world.layout, "world.layout")


@pytest.fixture(scope="session")
def furniture_cfg(base_world):
    return to_dataclass(FurnitureConfig, base_world.furniture, "world.furniture")


@pytest.fixture(scope="session")
def micro_world(tmp_path_factory):
    """Root of a generated micro world (built once per test session)."""
    root = tmp_path_factory.mktemp("micro_world")
    generate_world(root, world_cfg(), seed=0, workers=1, show_progress=False)
    return root


@pytest.fixture(scope="session", autouse=True)
def _private_cache_dir(tmp_path_factory):
    """Pre-flight checks remember what passed in a folder of the test session, not the user's cache dir."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FLONA_CACHE_DIR", str(tmp_path_factory.mktemp("flona_cache")))
        yield


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(autouse=True)
def _seed_and_one_thread():
    """Seeded, and one intra-op thread: tiny test models gain nothing from two, and lose a lot on a busy CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)


# The released data, by hand: one scene with floors 0 and 1 (test), one with floors 0 and 1 (train). Each floor:
# map side in px, a wall inside ((row0, row1, col0, col1) px) and a box of furniture (on the
# traversability map only); its trajectories run along +x at the given y (metres).
RELEASED_FLOORS = {
    "Adrian_0": ("test", 300, (0, 180, 147, 153), (40, 80, 40, 80), (0.6, 0.9, 1.1)),
    "Adrian_1": ("test", 300, (147, 153, 0, 180), (40, 80, 200, 240), (0.6, 0.9, 1.1)),
    "Beach_0": ("train", 240, (0, 0, 0, 0), (30, 60, 170, 200), (0.3, 0.5, 0.7)),
    "Beach_1": ("train", 240, (117, 123, 150, 240), (30, 60, 30, 60), (0.3, 0.5, 0.7)),
}
RELEASED_TRAJS = {0: 20, 2: 24, 10: 28}  # trajectory id -> frames (ids need not be contiguous)


def released_maps(side: int, wall, box) -> tuple[np.ndarray, np.ndarray]:
    """(side, side) uint8 floor plan and traversability map (0 = wall / obstacle), 1 cm / px."""
    plan = np.full((side, side), 255, np.uint8)
    plan[:6], plan[-6:], plan[:, :6], plan[:, -6:] = 0, 0, 0, 0
    plan[wall[0]:wall[1], wall[2]:wall[3]] = 0
    trav = plan.copy()
    trav[box[0]:box[1], box[2]:box[3]] = 0
    return plan, trav


def released_trajectory(name: str, k: int) -> np.ndarray:
    """(T, 4) [x, y, hx, hy] of trajectory ``k`` of floor ``name``: 0.045 m steps along +x, the heading
    point 6 frames ahead."""
    length, y = RELEASED_TRAJS[k], RELEASED_FLOORS[name][4][list(RELEASED_TRAJS).index(k)]
    xy = np.stack([-1.0 + 0.045 * np.arange(length + 6), np.full(length + 6, y)], -1)
    return np.concatenate([xy[:length], xy[6:]], 1)


def write_released_pair(parent: Path) -> tuple[Path, Path]:
    """``parent/datasets`` as unpacked (full-size frames and floor plans, the maps moved out) and
    ``parent/datasets_96``, its copy resized to 96 px that keeps ``trav_maps/``, in the released naming
    (DESIGN 1.3, README), with the files the authors' tools leave beside ours. Frame i of trajectory k of
    the n-th floor of RELEASED_FLOORS is the uniform colour (k, i, n)."""
    full, small = parent / "datasets", parent / "datasets_96"
    maps = small / "trav_maps"
    for n, (name, (split, side, wall, box, _)) in enumerate(RELEASED_FLOORS.items()):
        scene, floor = name.rsplit("_", 1)
        folder = maps / (scene if floor == "0" else name)
        folder.mkdir(parents=True)
        plan, trav = released_maps(side, wall, box)
        write_png(folder / "map.png", plan)
        write_png(folder / "foucused_map.png", plan)
        write_png(folder / f"floor_trav_test_{floor}_modified.png", trav)
        drawn = cv2.resize(plan, (200, 200), interpolation=cv2.INTER_NEAREST)  # stored at another scale
        for root, size in ((full, 128), (small, 96)):
            scene_dir = root / "scenes_117" / split / name
            scene_dir.mkdir(parents=True)
            write_png(scene_dir / "floorplan.png", drawn if size == 128 else cv2.resize(drawn, (96, 96),
                                                                                     interpolation=cv2.INTER_AREA))
            for k, length in RELEASED_TRAJS.items():
                traj_dir = scene_dir / f"traj_{k}"
                traj_dir.mkdir()
                traj = released_trajectory(name, k)
                np.save(traj_dir / f"traj_{k}.npy", traj)
                np.savetxt(traj_dir / f"traj_{k}.txt", traj, fmt="%f")
                write_png(traj_dir / f"traj_{k}.png", np.full((size, size, 3), 200, np.uint8))
                for i in range(length):
                    write_png(traj_dir / f"{i:05d}.png", np.full((size, size, 3), (k, i, n), np.uint8))
    np.savez(small / "scenes_117" / "train" / "dataset_n3_slack_3.npz", data_index=np.zeros((1, 2)))
    shapes = {name: side for name, (_, side, *_) in RELEASED_FLOORS.items()}
    np.save(maps / "floor_shapes.npy", np.array(shapes, dtype=object), allow_pickle=True)
    return full, small


@pytest.fixture(scope="session")
def released_pair(tmp_path_factory):
    """(datasets, datasets_96): the released data by hand (write_released_pair); copy it before changing it."""
    return write_released_pair(tmp_path_factory.mktemp("released"))
