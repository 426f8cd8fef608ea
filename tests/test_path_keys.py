"""A path setting that names a file where a folder is meant, or a folder where a checkpoint file is meant, ends the
command with one ``error:`` line naming the key, exit status 2, before anything runs."""

import pytest

from flona import evaluate, train
from flona.data import resize, validate
from test_errors import run
from test_train import TINY_MODEL


@pytest.fixture
def paths(tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    run_dir = tmp_path / "some_run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"")
    return tmp_path / "a_file", run_dir


TRAIN = ["+experiment=loc_gt", *TINY_MODEL]


@pytest.mark.parametrize("entry, key, kind, expected", [
    ("train", "data.root", "file", "is a file, not a folder: it names the dataset folder"),
    ("train", "run_dir", "file", "is a file, not a folder: it names the run's folder"),
    ("train", "ckpt_path", "folder", "is a folder, not a checkpoint file"),
    ("train", "data.table_cache_dir", "file", "is a file, not a folder: it names the folder the ray tables"),
    ("evaluate", "pose.checkpoint", "folder", "is a folder, not a checkpoint file"),
    ("evaluate", "evaluation.obstacles.checkpoint", "folder", "is a folder, not a checkpoint file"),
    ("evaluate", "data.root", "file", "is a file, not a folder"),
])
def test_a_path_key_of_the_wrong_kind_is_named(micro_world, paths, tmp_path, monkeypatch, capsys, entry, key, kind,
                                               expected):
    a_file, run_dir = paths
    value = a_file if kind == "file" else run_dir
    experiments = {"data.table_cache_dir": ["+experiment=f3loc"], "pose.checkpoint": ["+experiment=loc_astar_f3"]}
    extra = experiments.get(key, [])
    args = [*(TRAIN if entry == "train" and not extra else []), *extra, f"data.root={micro_world}",
            f"hydra.run.dir={tmp_path / 'run'}", f"{key}={value}"]
    main = train.main if entry == "train" else evaluate.main
    err = run(main, args, monkeypatch, capsys)
    assert err.startswith(f"error: {key}={value} {expected}") and len(err.strip().splitlines()) == 1, err
    if kind == "folder":
        assert f"(the run's checkpoint is {run_dir / 'checkpoints' / 'last.ckpt'})" in err


def test_the_dataset_commands_name_a_file_given_as_root(paths, tmp_path, monkeypatch, capsys):
    a_file, _ = paths
    err = run(validate.main, [str(a_file)], monkeypatch, capsys, argv=True)
    assert err == f"error: dataset root {a_file} is a file, not a folder (the folder that holds scenes_<N>/ and " \
                  "trav_maps/)\n"
    err = run(resize.main, [str(a_file), "--out", str(tmp_path / "out")], monkeypatch, capsys, argv=True)
    assert err.startswith(f"error: dataset root {a_file} is a file, not a folder")


def test_resize_names_bad_settings(micro_world, paths, tmp_path, monkeypatch, capsys):
    a_file, _ = paths
    err = run(resize.main, [str(micro_world), "--out", str(a_file)], monkeypatch, capsys, argv=True)
    assert err.startswith(f"error: --out {a_file} is a file, not a folder")
    err = run(resize.main, [str(micro_world), "--out", str(tmp_path / "o"), "--size", "64"], monkeypatch, capsys,
              argv=True)
    assert "--size 64 is larger than the frames" in err and "(32 px)" in err
    err = run(resize.main, [str(micro_world), "--out", str(micro_world / "copy"), "--size", "16"], monkeypatch, capsys,
              argv=True)
    assert "lies in the dataset" in err
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("x")
    err = run(resize.main, [str(micro_world), "--out", str(tmp_path / "busy"), "--size", "16"], monkeypatch, capsys,
              argv=True)
    assert "is not empty and holds no resized.json" in err
