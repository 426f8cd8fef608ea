import pytest

import corruptions as C
from flona.data.validate import main, png_header, validate_dataset


@pytest.fixture
def world(micro_world, tmp_path):
    """A private copy of the micro world to corrupt."""
    return C.copy_world(micro_world, tmp_path / "world")


@pytest.mark.parametrize("quick", [False, True])
@pytest.mark.parametrize("corrupt", [c for c in C.READ_BY_TRAINING if c is not C.empty_split]
                         + [C.floor_shapes_entry, C.no_map_folder])
def test_validator_names_the_file_and_the_fault(world, corrupt, quick, capsys):
    filename, message = corrupt(world)
    problems = validate_dataset(world.root, quick=quick)
    assert problems, "corruption not detected"
    assert any(p.path.name == filename and message in p.message for p in problems), [str(p) for p in problems]
    assert main([str(world.root)] + (["--quick"] if quick else [])) == 1
    assert message in capsys.readouterr().out


def test_splits_limit_the_check_and_an_empty_split_is_a_problem(world):
    C.missing_frame(world)  # in a train scene
    assert validate_dataset(world.root, splits=["val"]) == []
    filename, message = C.empty_split(world)
    problems = validate_dataset(world.root, splits=["val"])
    val_scene = world.ds.scenes("val")[0].name
    assert [(p.path.name, p.message) for p in problems][:2] == [(filename, message),
                                                               (val_scene, "no trajectories (traj_<k>/)")]
    # and the trajectories its evaluation pairs need, those without frames among them
    assert all(p.path.name.startswith("traj_") or p.path.name == "test_episodes.json" for p in problems[2:])
    assert validate_dataset(world.root, splits=["train"], frames=False) == []


def test_png_header_reads_size_and_mode(world):
    header = png_header(world.traj / "00000.png")
    assert (header.width, header.height, header.bit_depth, str(header)) == (32, 32, 8, "32x32 RGB 8-bit")


def test_clean_world_passes(world, capsys):
    assert validate_dataset(world.root) == []
    assert main([str(world.root), "--quick"]) == 0


def test_missing_root(tmp_path):
    problems = validate_dataset(tmp_path / "nowhere")
    assert len(problems) == 1 and "not found" in problems[0].message


def test_released_data_passes(released_pair):
    assert validate_dataset(released_pair[1]) == []
