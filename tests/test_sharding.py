"""A world made by several jobs (shards=K shard=i, a Hydra multirun) is byte for byte the world one process makes;
the last job to end completes it; its training copy (flona.data.resize) validates and trains."""

import hashlib
import multiprocessing as mp
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import world_cfg
from flona.config import compose
from flona.data.datamodule import FloNaDataModule
from flona.data.generation import generate_world, world_progress
from flona.data.reader import FloNaDataset
from flona.data.resize import main as resize_main
from flona.data.resize import resize_dataset
from flona.data.validate import validate_dataset
from flona.errors import ConfigError, DatasetError
from flona.runs import ensure_world
from flona.train import train
from test_train import TINY_MODEL


def sha256_tree(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``root``."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(root).rglob("*")) if p.is_file()}


def _shard(args):
    root, shards, shard = args
    return generate_world(root, world_cfg(), seed=0, workers=1, show_progress=False, shards=shards, shard=shard)


def test_shards_run_together_make_the_world_of_one_process(micro_world, tmp_path):
    root = tmp_path / "sharded"
    with mp.get_context("spawn").Pool(3) as pool:  # three jobs at once on one folder
        summaries = pool.map(_shard, [(root, 3, i) for i in range(3)])
    assert sorted(s["shard_scenes"] for s in summaries) == [1, 1, 1] and any(s["complete"] for s in summaries)
    assert sha256_tree(root) == sha256_tree(micro_world)
    assert not (root / ".staging").exists()


def test_the_last_shard_completes_the_world_and_a_finished_shard_does_nothing(micro_world, tmp_path):
    root = tmp_path / "w"
    first = generate_world(root, world_cfg(), seed=0, show_progress=False, shards=2, shard=1)
    assert (first["generated"], first["complete"], first["complete_scenes"]) == (1, False, 1)
    assert not (root / "trav_maps" / "floor_shapes.npy").exists()  # the world-level files wait for the last job
    assert world_progress(root, world_cfg(), 0) == world_progress(root) == (1, 3)
    with pytest.raises(DatasetError, match=r"is not complete \(1 of 3 scenes\): wait for the jobs"):
        ensure_world(compose("train", [f"data.root={root}"]))  # a training would read part of it
    before = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    again = generate_world(root, world_cfg(), seed=0, show_progress=False, shards=2, shard=1)
    assert again["generated"] == 0 and {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()} == before
    last = generate_world(root, world_cfg(), seed=0, show_progress=False, shards=2, shard=0)
    assert (last["generated"], last["complete"]) == (2, True)
    assert sha256_tree(root) == sha256_tree(micro_world)
    done = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    generate_world(root, world_cfg(), seed=0, show_progress=False, shards=2, shard=0)  # complete: nothing written
    assert {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()} == done


@pytest.mark.parametrize("shards, shard, message", [
    (0, 0, "shards must be at least 1"), (3, 3, r"shard must lie in 0 \.\. shards-1 = 0 \.\. 2"),
    (2, -1, "shard must lie in"), ("2", 0, "shards must be an integer")])
def test_bad_shard_settings_are_named(tmp_path, shards, shard, message):
    with pytest.raises(ConfigError, match=message):
        generate_world(tmp_path / "w", world_cfg(), shards=shards, shard=shard, show_progress=False)
    assert not (tmp_path / "w").exists()


def test_shards_do_not_overwrite(tmp_path):
    with pytest.raises(ConfigError, match="overwrite=true replaces the world"):
        generate_world(tmp_path / "w", world_cfg(), shards=2, shard=0, overwrite=True, show_progress=False)


def test_out_dir_that_is_a_file_is_named(tmp_path, monkeypatch, capsys):
    (tmp_path / "f").write_text("x")
    monkeypatch.setattr(sys, "argv", ["flona.generate", f"out_dir={tmp_path / 'f'}", "world=tiny",
                                      f"hydra.run.dir={tmp_path / 'run'}"])
    from flona.generate import main

    with pytest.raises(SystemExit) as exit_info:
        main()
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: out_dir={tmp_path / 'f'} is a file, not a folder: out_dir names the folder to write the "
                   "world in"]


# --- the tiny world as a multirun of three jobs, its training copy -------------------------------------------------
@pytest.fixture(scope="module")
def sharded_tiny(tmp_path_factory):
    """(tiny world made by 3 submitit_local jobs, the same world made in one process)."""
    base = tmp_path_factory.mktemp("sharded_tiny")
    one = base / "one"
    generate_world(one, compose("generate", ["world=tiny"]).world, seed=0, workers=1, show_progress=False)
    out = base / "sharded"
    run = subprocess.run([sys.executable, "-m", "flona.generate", "-m", "world=tiny", f"out_dir={out}", "seed=0",
                          "shards=3", "shard=0,1,2", "workers=1", "progress=false", "hydra/launcher=submitit_local",
                          f"hydra.sweep.dir={base / 'sweep'}"], capture_output=True, text=True, timeout=1200,
                         cwd=base)
    assert run.returncode == 0, run.stderr[-3000:]
    return out, one, base


@pytest.mark.slow
def test_a_tiny_world_made_by_three_submitit_jobs_is_the_one_process_world(sharded_tiny):
    out, one, base = sharded_tiny
    logs = "".join(p.read_text() for p in (base / "sweep" / ".submitit").rglob("*_log.out"))
    assert logs.count("world 'tiny', shard ") == 3  # three jobs,
    assert ": complete" in logs  # one of which completed the world: no command after them
    assert validate_dataset(out) == []
    assert sha256_tree(out) == sha256_tree(one)


@pytest.mark.slow
def test_the_training_copy_of_the_sharded_world_validates_and_trains(sharded_tiny, tmp_path, capsys):
    out, _, _ = sharded_tiny
    small = tmp_path / "tiny_32"
    assert resize_main([str(out), "--size", "32", "--out", str(small), "--workers", "2"]) == 0
    assert "complete" in capsys.readouterr().out
    assert validate_dataset(small) == []
    ds, copy = FloNaDataset(out), FloNaDataset(small)
    scene = ds.scenes("train")[0].name
    assert copy.frame(scene, 0, 0).shape == (32, 32, 3) and ds.frame(scene, 0, 0).shape == (64, 64, 3)
    assert os.path.samefile(ds.map_path(scene), copy.map_path(scene))  # maps and trajectories are hard links
    assert os.path.samefile(ds.trajectory_path(scene, 0), copy.trajectory_path(scene, 0))
    assert np.array_equal(copy.floor_plan(scene), ds.floor_plan(scene))  # the plan on the map grid, as before
    # training reads the same tensors from the copy as from the full-size frames at that size
    samples = [FloNaDataModule(str(r), image_size=32, horizon=8, num_workers=0, val_samples=4, check=False)
               for r in (out, small)]
    for dm in samples:
        dm.setup()
    for i in range(4):
        a, b = samples[0].val_set[i], samples[1].val_set[i]
        assert a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)
    metrics = train(compose("train", ["+experiment=loc_gt", *TINY_MODEL, f"data.root={small}",
                                      f"run_dir={tmp_path / 'run'}", "+debug=fast_dev_run"]))
    assert "val/ade" in metrics
