"""The reader on the released data by hand (conftest.write_released_pair): scenes_117, the map folder of
floor 0 without the floor suffix, floor_trav_test_<floor>_modified.png, a 96 px copy beside the full-size one."""

import shutil

import numpy as np
import pytest

from conftest import RELEASED_FLOORS, released_maps
from flona.data.reader import DatasetError, FloNaDataset
from flona.data.validate import validate_dataset
from flona.io import read_image, write_png


@pytest.fixture
def released(released_pair, tmp_path):
    """A private copy of the pair to change: (datasets, datasets_96)."""
    full, small = (tmp_path / p.name for p in released_pair)
    for src, dst in zip(released_pair, (full, small)):
        shutil.copytree(src, dst)
    return full, small


def test_reads_the_released_layout(released_pair):
    ds = FloNaDataset(released_pair[1])
    assert ds.scenes_dir == "scenes_117"
    assert [s.name for s in ds.scenes("train")] == ["Beach_0", "Beach_1"]
    assert [s.name for s in ds.scenes("test")] == ["Adrian_0", "Adrian_1"]
    assert ds.trajectory_ids("Adrian_1") == [0, 2, 10]
    traj = ds.trajectory("Adrian_1", 10)
    assert traj.shape == (28, 4) and traj.dtype == np.float64
    frames = ds.frame_paths("Adrian_1", 10)
    assert [p.name for p in frames][:3] == ["00000.png", "00001.png", "00002.png"] and len(frames) == 28
    assert ds.frame("Adrian_1", 10, 27).shape == (96, 96, 3) and ds.frame("Adrian_1", 10, 27)[0, 0, 1] == 27
    maps = released_pair[1] / "trav_maps"
    assert ds.map_dir("Adrian_0") == maps / "Adrian" and ds.map_dir("Beach_0") == maps / "Beach"
    assert ds.map_dir("Adrian_1") == maps / "Adrian_1"
    assert ds.trav_map_path("Adrian_0").name == "floor_trav_test_0_modified.png"
    assert ds.trav_map_path("Adrian_1").name == "floor_trav_test_1_modified.png"
    for name, (_, side, wall, box, _) in RELEASED_FLOORS.items():  # each floor gets its own maps
        plan, trav = released_maps(side, wall, box)
        assert np.array_equal(ds.map(name), plan) and np.array_equal(ds.trav_map(name), trav)
        assert ds.floor_shape(name) == side
        frame = ds.map_frame(name)
        assert (frame.height, frame.width, frame.resolution) == (side, side, 0.01)
    assert ds.floor_shapes == {"Adrian_0": 300, "Adrian_1": 300, "Beach_0": 240, "Beach_1": 240}
    assert ds.scene_meta("Adrian_0") is None and ds.test_episodes("Adrian_1") is None


def test_floor_plan_lies_on_the_map_grid(released):
    ds = FloNaDataset(released[1])
    assert read_image(ds.scene("Adrian_1").dir / "floorplan.png", grey=True).shape == (96, 96)
    assert np.array_equal(ds.floor_plan("Adrian_1"), ds.map("Adrian_1"))  # a resized copy: map.png instead
    drawn = ds.map("Adrian_1")
    drawn[100:110, 100:110] = 0
    write_png(ds.scene("Adrian_1").dir / "floorplan.png", drawn)  # drawn on the map grid: used as it is
    assert np.array_equal(ds.floor_plan("Adrian_1"), drawn)
    (ds.scene("Adrian_1").dir / "floorplan.png").unlink()
    assert np.array_equal(ds.floor_plan("Adrian_1"), ds.map("Adrian_1"))


def test_the_authors_file_name_and_format_1_folders_read(released):
    maps = released[1] / "trav_maps"
    trav = read_image(maps / "Adrian_1" / "floor_trav_test_1_modified.png", grey=True)
    for folder, floor in (("Adrian_1", 1), ("Beach", 0)):
        name = maps / folder / f"floor_trav_test_{floor}_modified.png"
        name.rename(name.with_name(f"floor_trav_test_{floor}_modified_8bit.png"))
    (maps / "Beach").rename(maps / "Beach_0")  # flona's format 1 named the floor-0 folder <Scene>_0
    ds = FloNaDataset(released[1])
    assert ds.trav_map_path("Adrian_1").name == "floor_trav_test_1_modified_8bit.png"
    assert np.array_equal(ds.trav_map("Adrian_1"), trav)
    assert ds.map_dir("Beach_0") == maps / "Beach_0" and ds.map("Beach_0").shape == (240, 240)
    assert validate_dataset(released[1]) == []


def test_a_copy_without_maps_names_the_folder_beside_it(released):
    full, small = released
    ds = FloNaDataset(full)
    assert ds.trajectory("Adrian_0", 2).shape == (24, 4) and ds.frame("Adrian_0", 2, 0).shape == (128, 128, 3)
    hint = rf"no trav_maps/ folder in {full}.*{small / 'trav_maps'}.*ln -s {small / 'trav_maps'} {full / 'trav_maps'}"
    for read in (ds.trav_map, ds.map_frame, ds.floor_plan, ds.floor_shape):
        with pytest.raises(DatasetError, match=hint):
            read("Adrian_1")
    problems = validate_dataset(full)
    assert len(problems) == 1 and problems[0].path == full / "trav_maps" and "ln -s" in problems[0].message
    (full / "trav_maps").symlink_to(small / "trav_maps")
    ds = FloNaDataset(full)
    assert np.array_equal(ds.floor_plan("Adrian_1"), FloNaDataset(small).floor_plan("Adrian_1"))
    assert validate_dataset(full) == []


def test_clear_errors(released, tmp_path):
    root = released[1]
    with pytest.raises(DatasetError, match="dataset root not found"):
        FloNaDataset(tmp_path / "missing")
    (root / "scenes_9" / "train").mkdir(parents=True)
    with pytest.raises(DatasetError, match=r"exactly one scenes folder.*scenes_117.*scenes_9"):
        FloNaDataset(root)
    ds = FloNaDataset(root, scenes_dir="scenes_117")
    with pytest.raises(DatasetError, match="scene 'Nowhere_0' not in"):
        ds.trajectory("Nowhere_0", 0)
    with pytest.raises(DatasetError, match="trajectory file not found"):
        ds.trajectory("Adrian_0", 1)
    shapes = dict(ds.floor_shapes)
    del shapes["Adrian_1"]
    np.save(root / "trav_maps" / "floor_shapes.npy", np.array(shapes, dtype=object), allow_pickle=True)
    with pytest.raises(DatasetError, match="no entry for scene Adrian_1 in .*floor_shapes.npy"):
        FloNaDataset(root, "scenes_117").floor_shape("Adrian_1")
    (root / "trav_maps" / "Adrian_1" / "floor_trav_test_1_modified.png").unlink()
    with pytest.raises(DatasetError, match="floor_trav_test_1_modified.png or floor_trav_test_1_modified_8bit.png"):
        ds.trav_map("Adrian_1")
    shutil.rmtree(root / "trav_maps" / "Adrian_1")  # floor 1 never falls back to floor 0's folder
    with pytest.raises(DatasetError, match=r"no map folder for scene Adrian_1 \(floor 1\): expected [^ ]*/Adrian_1$"):
        ds.map("Adrian_1")
    (root / "scenes_117" / "test" / "Cottonport").mkdir()
    with pytest.raises(DatasetError, match="'Cottonport' is not <Scene>_<floor>"):
        FloNaDataset(root, "scenes_117").map("Cottonport")
