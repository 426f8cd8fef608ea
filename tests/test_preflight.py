"""The pre-flight check: what it stops, what it lets through with a note, and its cache outside the dataset."""

import os

import pytest

import corruptions as C
from flona.data import preflight as P
from flona.data.datamodule import FloNaDataModule
from flona.data.reader import DatasetError


@pytest.fixture
def world(micro_world, tmp_path):
    return C.copy_world(micro_world, tmp_path / "world")


def test_passes_once_then_remembers_outside_the_dataset(world, monkeypatch, capsys):
    before = C.snapshot(world.root)
    P.preflight(world.root, ["train", "test"])
    assert "passed in" in capsys.readouterr().out
    records = list((P.cache_dir() / "preflight").glob("*.json"))
    assert records and all(world.root not in r.parents for r in records)

    def no_second_check(*args, **kwargs):
        raise AssertionError("an unchanged dataset was validated again")

    monkeypatch.setattr(P, "validate_dataset", no_second_check)
    P.preflight(world.root, ["test", "train"])
    assert "unchanged since it passed" in capsys.readouterr().out
    assert C.snapshot(world.root) == before


def test_a_changed_file_is_checked_again(world):
    P.preflight(world.root, ["train"])
    filename, message = C.truncated_frame(world)
    with pytest.raises(DatasetError, match=f"{filename}: .*{message}"):
        P.preflight(world.root, ["train"])


def test_a_file_touched_in_place_is_checked_again(world):
    P.preflight(world.root, ["train"])
    frame = world.traj / "00001.png"
    stat = frame.stat()
    frame.write_bytes(b"x" * stat.st_size)  # same size, new contents
    os.utime(frame, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    with pytest.raises(DatasetError, match="00001.png: unreadable image"):
        P.preflight(world.root, ["train"])


def test_the_failure_lists_the_problems_and_what_to_do(world):
    C.missing_frame(world)
    C.on_obstacle(world)
    with pytest.raises(DatasetError) as info:
        P.preflight(world.root, ["train", "test"])
    text = str(info.value)
    assert "2 problem(s)" in text and "00004.png" in text and "traj_0.npy: 1 of" in text
    assert "python -m flona.data.validate" in text and "data.check=false" in text


def test_only_the_splits_read_are_checked(world, capsys):
    C.missing_frame(world)  # a train scene
    P.preflight(world.root, ["test"])
    P.preflight(world.root, ["train"], frames=False)
    with pytest.raises(DatasetError):
        P.preflight(world.root, ["train"])


def test_missing_floor_shapes_is_fine_and_said_so(world, capsys):
    (world.root / "trav_maps" / "floor_shapes.npy").unlink()
    for _ in range(2):  # checked, then remembered: the note is printed both times
        P.preflight(world.root, ["train", "test"])
        assert "floor_shapes.npy is missing" in capsys.readouterr().out


def test_data_check_false_skips_it(world):
    C.missing_frame(world)
    with pytest.raises(DatasetError, match="00004.png"):
        FloNaDataModule(str(world.root), horizon=8, image_size=32, num_workers=0)
    FloNaDataModule(str(world.root), horizon=8, image_size=32, num_workers=0, check=False)
