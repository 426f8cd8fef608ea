"""The reader on a small hand-made dataset in the official naming (scenes_117, floor_shapes.npy, map names)."""

import numpy as np
import pytest

from flona.data.reader import DatasetError, FloNaDataset
from flona.data.validate import validate_dataset
from flona.io import write_png


@pytest.fixture
def official(tmp_path):
    root = tmp_path / "flona_official"
    shapes = {}
    for split, scene in (("train", "Adrian_0"), ("train", "Beach_1"), ("test", "Cottonport_0")):
        scene_dir = root / "scenes_117" / split / scene
        map_dir = root / "trav_maps" / scene
        scene_dir.mkdir(parents=True)
        map_dir.mkdir(parents=True)
        plan = np.full((300, 300), 255, np.uint8)
        plan[:5], plan[-5:], plan[:, :5], plan[:, -5:] = 0, 0, 0, 0
        write_png(scene_dir / "floorplan.png", plan)
        write_png(map_dir / "map.png", plan)
        write_png(map_dir / "floor_trav_test_0_modified_8bit.png", plan)
        shapes[scene] = 300
        for k in (0, 2, 10):  # numbering need not be contiguous
            traj_dir = scene_dir / f"traj_{k}"
            traj_dir.mkdir()
            T = 3 + k
            xy = np.stack([np.linspace(-0.5, 0.5, T), np.zeros(T)], -1)
            np.save(traj_dir / f"traj_{k}.npy", np.concatenate([xy, xy + [0.27, 0.0]], 1))
            for i in range(T):
                write_png(traj_dir / f"{i:05d}.png", np.full((8, 8, 3), i, np.uint8))
    np.save(root / "trav_maps" / "floor_shapes.npy", np.array(shapes, dtype=object), allow_pickle=True)
    return root


def test_reads_official_layout(official):
    ds = FloNaDataset(official)
    assert ds.scenes_dir == "scenes_117"
    assert [s.name for s in ds.scenes("train")] == ["Adrian_0", "Beach_1"]
    assert [s.name for s in ds.scenes("test")] == ["Cottonport_0"]
    assert ds.trajectory_ids("Beach_1") == [0, 2, 10]
    traj = ds.trajectory("Beach_1", 10)
    assert traj.shape == (13, 4) and traj.dtype == np.float64
    frames = ds.frame_paths("Beach_1", 10)
    assert [p.name for p in frames][:3] == ["00000.png", "00001.png", "00002.png"] and len(frames) == 13
    assert ds.frame("Beach_1", 10, 12)[0, 0, 0] == 12
    assert ds.floor_shapes == {"Adrian_0": 300, "Beach_1": 300, "Cottonport_0": 300}
    frame = ds.map_frame("Adrian_0")
    assert (frame.height, frame.width, frame.resolution) == (300, 300, 0.01)
    assert ds.floor_plan("Adrian_0").shape == (300, 300)
    assert ds.scene_meta("Adrian_0") is None and ds.test_episodes("Cottonport_0") is None
    assert validate_dataset(official) == []


def test_floor_plan_falls_back_to_map(official):
    (official / "scenes_117" / "train" / "Adrian_0" / "floorplan.png").unlink()
    assert FloNaDataset(official).floor_plan("Adrian_0").shape == (300, 300)


def test_clear_errors(official, tmp_path):
    with pytest.raises(DatasetError, match="dataset root not found"):
        FloNaDataset(tmp_path / "missing")
    (official / "scenes_9" / "train").mkdir(parents=True)
    with pytest.raises(DatasetError, match=r"exactly one scenes folder.*scenes_117.*scenes_9"):
        FloNaDataset(official)
    ds = FloNaDataset(official, scenes_dir="scenes_117")
    with pytest.raises(DatasetError, match="scene 'Nowhere_0' not in"):
        ds.trajectory("Nowhere_0", 0)
    with pytest.raises(DatasetError, match="trajectory file not found"):
        ds.trajectory("Adrian_0", 1)
