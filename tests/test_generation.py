import filecmp
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import world_cfg
from flona.config import compose
from flona.data.generation import FORMAT_VERSION, generate_world, plan_world
from flona.data.reader import FloNaDataset
from flona.data.validate import validate_dataset
from flona.data.writer import SceneWriter


def _files(root: Path) -> dict[str, Path]:
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("*")) if p.is_file()}


def _assert_identical(a: Path, b: Path):
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys()
    different = [k for k in fa if not filecmp.cmp(fa[k], fb[k], shallow=False)]
    assert not different, f"files differ: {different[:5]}"


def test_world_layout_and_contents(micro_world):
    ds = FloNaDataset(micro_world)
    assert ds.scenes_dir == "scenes_3"
    assert [s.split for s in ds.scenes()] == ["train", "val", "test"]  # one of two scenes held out, a val scene
    val = ds.scenes("val")[0]
    assert val.name == "Medium002_0" and ds.recovery_episodes(val.name)  # drawn as the train scenes are
    assert len(ds.test_episodes(val.name)) == 6  # and with evaluation pairs (rollouts during training)
    rendered, frameless = ds.trajectory_ids(val.name), ds.frameless_ids(val.name)
    assert set(ds.recovery_episodes(val.name)) <= set(rendered)  # the off-path episodes keep their ids ...
    assert {p["traj"] for p in ds.test_episodes(val.name)} - set(rendered) == frameless  # ... pairs come after
    assert frameless and min(frameless) > max(rendered)
    test = ds.scenes("test")[0]
    pairs = ds.test_episodes(test.name)
    # tiny: 6 pairs per test scene; the micro world renders 3 episodes there, the other 3 are pairs only
    assert len(pairs) == 6 and [p["traj"] for p in pairs] == list(range(6))
    assert ds.trajectory_ids(test.name) == [0, 1, 2]  # the episodes, with frames
    assert ds.trajectory_ids(test.name, frameless=True) == list(range(6)) and ds.frameless_ids(test.name) == {3, 4, 5}
    for pair in pairs:  # every pair has its expert trajectory; the three beyond the rendered ones have no frames
        traj = ds.trajectory(test.name, pair["traj"])
        assert np.allclose(pair["goal"], traj[-1, :2]) and np.allclose(pair["start"], traj[0, :2])
        assert "expert_path" not in pair
        assert bool(ds.frame_paths(test.name, pair["traj"])) == (pair["traj"] < 3)
        assert pair["shortest_path_length"] >= np.linalg.norm(np.subtract(pair["goal"], pair["start"])) - 1e-6
        # the geodesic: no longer than the expert's path, which keeps clearance (up to the grids' rounding)
        assert pair["shortest_path_length"] <= pair["expert_path_length"] + 0.05
    assert set(ds.floor_shapes) == {s.name for s in ds.scenes()}
    for s in ds.scenes():
        assert ds.floor_shapes[s.name] == ds.map(s.name).shape[1]
        k = ds.trajectory_ids(s.name)[0]
        assert ds.frame(s.name, k, 0).shape == (32, 32, 3)
    assert validate_dataset(micro_world) == []


def _layout(root: Path) -> set[str]:
    """The file names of a dataset root as templates: <N>, <split>, <Scene>, <floor>, <k>, <i>."""
    out = set()
    for path in root.rglob("*"):
        if not path.is_file():
            continue
        rel = re.sub(r"^scenes_\d+/(train|val|test)/", "scenes_<N>/<split>/", path.relative_to(root).as_posix())
        rel = re.sub(r"^(scenes_<N>/<split>/)[A-Za-z0-9]+_\d+/", r"\1<Scene>_<floor>/", rel)
        rel = re.sub(r"/\d{5}\.png$", "/<i>.png", re.sub(r"traj_\d+", "traj_<k>", rel))
        maps = re.fullmatch(r"trav_maps/[A-Za-z0-9]+(?:_(\d+))?/(.+)", rel)
        if maps and maps.group(1) is None:
            rel = f"trav_maps/<Scene>/{maps.group(2)}"
        elif maps:
            rel = f"trav_maps/<Scene>_<floor>/{maps.group(2).replace(f'_{maps.group(1)}_', '_<floor>_')}"
        out.add(rel)
    return out


SCENE = "scenes_<N>/<split>/<Scene>_<floor>"
GENERATED_ONLY = {"world.json", f"{SCENE}/scene.json", f"{SCENE}/test_episodes.json"}
RELEASED_ONLY = {"trav_maps/<Scene>/foucused_map.png", "trav_maps/<Scene>_<floor>/foucused_map.png",
                 f"{SCENE}/traj_<k>/traj_<k>.txt", f"{SCENE}/traj_<k>/traj_<k>.png",
                 "scenes_<N>/<split>/dataset_n3_slack_3.npz"}  # what the authors' tools leave and flona needs not


def test_generated_worlds_are_laid_out_as_the_released_data(micro_world, released_pair, tmp_path):
    released = _layout(released_pair[1]) - RELEASED_ONLY
    assert "trav_maps/<Scene>/floor_trav_test_0_modified.png" in released
    assert "trav_maps/<Scene>_<floor>/floor_trav_test_<floor>_modified.png" in released
    upper = {t for t in released if t.startswith("trav_maps/<Scene>_<floor>/")}
    assert _layout(micro_world) - GENERATED_ONLY == released - upper  # the generator's scenes are floor 0
    writer = SceneWriter(tmp_path, "scenes_1", "train", "Hall004_1")  # what a floor-1 scene would get
    writer.write_maps(np.full((20, 20), 255, np.uint8), np.full((20, 20), 255, np.uint8))
    writer.commit()
    assert {t for t in _layout(tmp_path) if t.startswith("trav_maps/")} == upper
    assert (tmp_path / "trav_maps" / "Hall004_1" / "floor_trav_test_1_modified.png").is_file()


def test_format_1_worlds_read_and_are_not_extended(micro_world, tmp_path):
    root = tmp_path / "old"
    shutil.copytree(micro_world, root)
    ds = FloNaDataset(micro_world)
    for s in ds.scenes():  # as flona wrote worlds before it followed the released naming
        old = root / "trav_maps" / s.name
        (root / "trav_maps" / ds.map_dir(s.name).name).rename(old)
        (old / "floor_trav_test_0_modified.png").rename(old / "floor_trav_test_0_modified_8bit.png")
    record = json.loads((root / "world.json").read_text())
    (root / "world.json").write_text(json.dumps({**record, "format": 1}))
    old_ds = FloNaDataset(root)
    for s in ds.scenes():
        assert np.array_equal(old_ds.trav_map(s.name), ds.trav_map(s.name))
        assert old_ds.map_dir(s.name).name == s.name
    assert validate_dataset(root) == []
    with pytest.raises(ValueError, match=rf"format 1 .*writes format {FORMAT_VERSION}; it still reads as it is;"
                                         r".*overwrite=true"):
        generate_world(root, world_cfg(), seed=0, show_progress=False)


def test_same_seed_same_bytes_other_seed_other_world(micro_world, tmp_path):
    generate_world(tmp_path / "again", world_cfg(), seed=0, show_progress=False)
    _assert_identical(micro_world, tmp_path / "again")
    generate_world(tmp_path / "other", world_cfg(), seed=1, show_progress=False)
    a = np.load(next((micro_world).rglob("traj_0.npy")))
    b = np.load(next((tmp_path / "other").rglob("traj_0.npy")))
    assert a.shape != b.shape or not np.allclose(a, b)


def test_two_workers_give_the_same_world(micro_world, tmp_path):
    generate_world(tmp_path / "w2", world_cfg(), seed=0, workers=2, show_progress=False)
    _assert_identical(micro_world, tmp_path / "w2")


def test_resume_after_interrupted_run(micro_world, tmp_path, monkeypatch):
    root = tmp_path / "resumed"
    first, second, _ = plan_world(world_cfg(), 0)
    calls = {"n": 0}
    original = SceneWriter.write_episode

    def dying(self, *args, **kwargs):
        calls["n"] += self.name == second.name
        if calls["n"] == 2:  # die inside the second scene
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(SceneWriter, "write_episode", dying)
    with pytest.raises(KeyboardInterrupt):
        generate_world(root, world_cfg(), seed=0, show_progress=False)
    monkeypatch.setattr(SceneWriter, "write_episode", original)
    done = root / "scenes_3" / first.split / first.name
    assert done.is_dir() and not (root / "scenes_3" / second.split / second.name).exists()
    stamp = (done / "traj_0" / "traj_0.npy").stat().st_mtime_ns
    generate_world(root, world_cfg(), seed=0, show_progress=False)
    assert (done / "traj_0" / "traj_0.npy").stat().st_mtime_ns == stamp  # complete scenes are kept
    _assert_identical(micro_world, root)


def test_val_scenes_come_after_and_leave_the_others_as_they_were():
    without = plan_world(world_cfg(["world.val_scenes=0"]), 0)
    small = compose("generate", ["world=small", "world.val_scenes=3"]).world  # 3 val scenes, whatever the preset's
    tasks = plan_world(small, 0)
    assert [t.split for t in tasks].count("val") == 3 and [t.split for t in tasks[-3:]] == ["val"] * 3
    assert [t.size_class for t in tasks[-3:]] == ["small", "medium", "large"]  # the train shares of sizes
    with_val = plan_world(world_cfg(), 0)
    assert with_val[:len(without)] == without  # train and test scenes: same names, seeds and splits
    assert plan_world(compose("generate", ["world=small", "world.val_scenes=0"]).world, 0) == tasks[:-3]
    with pytest.raises(ValueError, match="world.val_scenes"):
        plan_world(world_cfg(["world.val_scenes=-1"]), 0)


def test_the_wide_camera_preset_sees_the_same_scenes():
    """world=small_fov90 differs from the default in its camera only: same scenes, seeds and splits."""
    wide = compose("generate", ["world=small_fov90"]).world
    assert wide.camera.fov == 90.0 and wide.name == "small_fov90"
    assert plan_world(wide, 0) == plan_world(compose("generate", ["world=small"]).world, 0)


def test_refuses_to_mix_worlds(micro_world, tmp_path):
    with pytest.raises(ValueError, match="other parameters"):
        generate_world(micro_world, world_cfg(["world.camera.resolution=40"]), seed=0, show_progress=False)
    (tmp_path / "stuff.txt").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        generate_world(tmp_path, world_cfg(), seed=0, show_progress=False)


def test_bad_config_keys_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"world.layout: unknown key\(s\) \['doors'\]"):
        generate_world(tmp_path / "w", world_cfg(["+world.layout.doors=3"]), show_progress=False)
    with pytest.raises(ValueError, match="door_width"):
        generate_world(tmp_path / "w", world_cfg(["world.layout.door_width=[0.5,0.9]"]), show_progress=False)


@pytest.mark.slow
def test_command_line_generates_a_valid_tiny_world(tmp_path):
    out = tmp_path / "tiny"
    run = subprocess.run([sys.executable, "-m", "flona.generate", "world=tiny", f"out_dir={out}", "seed=0",
                          f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert f"is at {out}" in run.stdout
    check = subprocess.run([sys.executable, "-m", "flona.data.validate", str(out)], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout[-2000:]
    assert "no problems found" in check.stdout
