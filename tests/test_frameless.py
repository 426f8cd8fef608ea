"""Evaluation pairs beyond the rendered episodes have their expert trajectory without frames: readers of frames
(training, the localizer, the frame checks) never see them, evaluation and the validator do; worlds of format 2
(the way in the pair as ``expert_path``, grey maps) still read and validate."""

import json
import shutil

import cv2
import numpy as np
import pytest

from flona.data import layout as L
from flona.data.datamodule import FloNaDataModule
from flona.data.reader import FloNaDataset
from flona.data.validate import validate_dataset
from flona.evaluation.benchmark import load_benchmark
from flona.io import read_image, write_png
from flona.localization.dataset import LocalizerFrames


def _frameless(ds: FloNaDataset) -> dict[str, frozenset[int]]:
    return {s.name: ds.frameless_ids(s.name) for s in ds.scenes() if ds.frameless_ids(s.name)}


def test_only_evaluated_scenes_have_frameless_trajectories(micro_world):
    ds = FloNaDataset(micro_world)
    frameless = _frameless(ds)
    assert {ds.scene(name).split for name in frameless} == {"val", "test"}
    for name, ids in frameless.items():
        assert ids.isdisjoint(ds.trajectory_ids(name)) and ids <= set(ds.trajectory_ids(name, frameless=True))
        assert all(not ds.frame_paths(name, k) and not ds.has_frames(name, k) for k in ids)
        assert {p["traj"] for p in ds.test_episodes(name)} >= ids


def test_training_and_the_localizer_never_read_frameless_trajectories(micro_world):
    ds = FloNaDataset(micro_world)
    frameless = {(name, k) for name, ids in _frameless(ds).items() for k in ids}
    dm = FloNaDataModule(str(micro_world), image_size=32, horizon=8, num_workers=0, val_samples=64, check=False)
    dm.setup()
    assert not frameless & set(dm.train_set.episode_keys)
    assert not frameless & {(scene, k) for scene, k, *_ in dm.val_set.items}  # the val split has some
    for split in ("val", "test"):
        frames = LocalizerFrames(ds, split, image_size=32, columns=8)
        assert not frameless & {(scene, k) for scene, k, _ in frames.index}
        assert all(ds.frame_path(scene, k, i).is_file() for scene, k, i in frames.index)


def test_evaluation_reads_every_expert_way_from_its_trajectory(micro_world):
    ds = FloNaDataset(micro_world)
    bench = load_benchmark(ds, "test")
    assert len(bench.episodes) == sum(len(ds.test_episodes(s.name)) for s in ds.scenes("test"))
    for spec in bench.episodes:
        traj = ds.trajectory(spec.scene, spec.traj)
        assert np.array_equal(spec.expert_path, traj[:, :2])


@pytest.fixture
def world(micro_world, tmp_path):
    shutil.copytree(micro_world, tmp_path / "w")
    return tmp_path / "w"


def test_the_validator_names_a_pair_without_its_trajectory(world):
    ds = FloNaDataset(world)
    name, ids = next(iter(_frameless(ds).items()))
    k = max(ids)
    shutil.rmtree(L.traj_dir(ds.scene(name).dir, k))
    problems = [str(p) for p in validate_dataset(world)]
    assert any(f"pair {len(ds.test_episodes(name)) - 1}: no trajectory file traj_{k}/traj_{k}.npy" in p
               for p in problems), problems
    assert any(p.endswith(f"traj_{k}: listed in scene.json (trajs_without_frames) but missing") for p in problems)


def test_the_validator_names_frames_in_a_trajectory_listed_without(world):
    ds = FloNaDataset(world)
    name, ids = next(iter(_frameless(ds).items()))
    k = min(ids)
    write_png(L.traj_dir(ds.scene(name).dir, k) / "00000.png", np.zeros((32, 32, 3), np.uint8))
    problems = [str(p) for p in validate_dataset(world)]
    assert any("1 frame(s) in a trajectory that scene.json lists as having none" in p for p in problems), problems


def test_a_format_2_world_still_reads_and_validates(world, micro_world):
    """As flona wrote worlds before: pairs without frames carry their way as expert_path (every 6th position) and
    have no trajectory file, scene.json lists nothing, map.png and floorplan.png are grey."""
    ds = FloNaDataset(world)
    for name, ids in _frameless(ds).items():
        scene = ds.scene(name).dir
        pairs = ds.test_episodes(name)
        for pair in pairs:
            if pair["traj"] in ids:
                pair["expert_path"] = np.round(ds.trajectory(name, pair["traj"])[::6, :2], 4).tolist()
                shutil.rmtree(L.traj_dir(scene, pair["traj"]))
        (scene / L.TEST_EPISODES_FILE).write_text(json.dumps(pairs))
        meta = ds.scene_meta(name)
        del meta[L.FRAMELESS_KEY]
        (scene / L.SCENE_META_FILE).write_text(json.dumps(meta))
    for entry in ds.scenes():
        for path in (ds.map_path(entry.name), entry.dir / L.FLOOR_PLAN_FILE):
            write_png(path, read_image(path, grey=True))
    record = json.loads((world / L.WORLD_FILE).read_text())
    (world / L.WORLD_FILE).write_text(json.dumps({**record, "format": 2}))
    old = FloNaDataset(world)
    assert not _frameless(old)
    assert cv2.imread(str(old.map_path(old.scenes()[0].name)), cv2.IMREAD_UNCHANGED).ndim == 2
    assert validate_dataset(world) == []
    bench = load_benchmark(old, "test")
    assert len(bench.episodes) == sum(len(old.test_episodes(s.name)) for s in old.scenes("test"))
    new = FloNaDataset(micro_world)
    for entry in new.scenes():
        assert np.array_equal(old.floor_plan(entry.name), new.floor_plan(entry.name))
        assert np.array_equal(old.map(entry.name), new.map(entry.name))
