import shutil

import numpy as np
import pytest

from flona.data.reader import FloNaDataset
from flona.data.validate import main, validate_dataset
from flona.io import write_png


@pytest.fixture
def world(micro_world, tmp_path):
    """A private copy of the micro world to corrupt."""
    root = tmp_path / "world"
    shutil.copytree(micro_world, root)
    ds = FloNaDataset(root)
    scene = ds.scenes("train")[0]
    return root, ds, scene, scene.dir / "traj_0"


def _corrupt_image(w):
    (w[3] / "00001.png").write_bytes(b"not a png")
    return "00001.png", "unreadable image"


def _wrong_shape(w):
    np.save(w[3] / "traj_0.npy", np.zeros((5, 3)))
    return "traj_0.npy", "expected (T, 4)"


def _nan(w):
    traj = np.load(w[3] / "traj_0.npy")
    traj[2, 1] = np.nan
    np.save(w[3] / "traj_0.npy", traj)
    return "traj_0.npy", "NaN"


def _truncated(w):
    data = (w[3] / "traj_0.npy").read_bytes()
    (w[3] / "traj_0.npy").write_bytes(data[:40])
    return "traj_0.npy", "unreadable trajectory"


def _missing_frame(w):
    last = sorted(w[3].glob("*.png"))[-1]
    last.unlink()
    return "traj_0", f"frames missing: {last.name}"


def _on_obstacle(w):
    traj = np.load(w[3] / "traj_0.npy")
    traj[5, :2] = [100.0, 100.0]  # far off the map
    np.save(w[3] / "traj_0.npy", traj)
    return "traj_0.npy", "lie on obstacles"


def _map_size(w):
    trav = w[1].trav_map_path(w[2].name)
    image = w[1].trav_map(w[2].name)
    write_png(trav, image[:-10])
    return trav.name, "differs from map.png"


def _floor_shapes(w):
    shapes = dict(w[1].floor_shapes)
    del shapes[w[2].name]
    np.save(w[0] / "trav_maps" / "floor_shapes.npy", np.array(shapes, dtype=object), allow_pickle=True)
    return "floor_shapes.npy", f"no entry for scene {w[2].name}"


def _no_trav_map(w):
    w[1].trav_map_path(w[2].name).unlink()
    return w[2].name, "no traversability map"


@pytest.mark.parametrize("corrupt", [_corrupt_image, _wrong_shape, _nan, _truncated, _missing_frame, _on_obstacle,
                                     _map_size, _floor_shapes, _no_trav_map])
def test_validator_names_the_file_and_the_fault(world, corrupt, capsys):
    filename, message = corrupt(world)
    problems = validate_dataset(world[0])
    assert problems, "corruption not detected"
    assert any(p.path.name == filename and message in p.message for p in problems), [str(p) for p in problems]
    assert main([str(world[0])]) == 1
    assert message in capsys.readouterr().out


def test_clean_world_passes(world, capsys):
    assert validate_dataset(world[0]) == []
    assert main([str(world[0]), "--quick"]) == 0


def test_missing_root(tmp_path):
    problems = validate_dataset(tmp_path / "nowhere")
    assert len(problems) == 1 and "not found" in problems[0].message
