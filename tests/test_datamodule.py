import numpy as np
import pytest
import torch

from flona.data.datamodule import FixedSegments, FloNaDataModule, SegmentStream
from flona.data.reader import FloNaDataset
from flona.data.segments import SegmentConfig, SegmentSampler, to_robot_frame
from flona.data.transforms import prepare_image


@pytest.fixture(scope="module")
def cfg():
    return SegmentConfig(context_size=3, horizon=8, image_size=32)


def test_batch_shapes(micro_world):
    dm = FloNaDataModule(str(micro_world), horizon=8, image_size=32, batch_size=4, num_workers=0, val_samples=6)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    shapes = {k: tuple(v.shape) for k, v in batch.items()}
    assert shapes == {"obs_images": (4, 4, 3, 32, 32), "floor_plan": (4, 3, 32, 32), "position": (4, 2),
                      "yaw": (4,), "heading_point": (4, 2), "goal": (4, 2), "waypoints": (4, 8, 2), "distance": (4,)}
    assert all(v.dtype == torch.float32 for v in batch.values())
    assert len(list(dm.val_dataloader())) == 2  # 6 samples in batches of 4


def test_goal_is_resampled_ahead_and_targets_follow_the_expert(micro_world, cfg):
    sampler = SegmentSampler(FloNaDataset(micro_world), cfg)
    scene, k = sampler.episodes("train")[0]
    traj = sampler.trajectory(scene, k)
    rng = np.random.default_rng(0)
    offsets = []
    for _ in range(50):
        t, g = sampler.draw_indices(rng, len(traj))
        assert t + cfg.horizon <= g <= len(traj) - 1
        offsets.append(g - t)
        s = sampler.sample(scene, k, t, g)
        assert np.allclose(s["goal"], traj[g, :2]) and s["distance"] == g - t
        # waypoints are the next H_p expert positions, expressed in the robot frame at t
        expected = to_robot_frame(traj[t + 1:t + 1 + cfg.horizon, :2], traj[t, :2], float(s["yaw"]))
        assert np.allclose(s["waypoints"], expected, atol=1e-5)
    assert len(set(offsets)) > 10  # goals really vary


def test_robot_frame_points_forward():
    assert np.allclose(to_robot_frame(np.array([[1.0, 1.0]]), np.array([1.0, 0.0]), np.pi / 2), [[1.0, 0.0]])


def test_distance_in_metres(micro_world):
    sampler = SegmentSampler(FloNaDataset(micro_world), SegmentConfig(horizon=8, image_size=32,
                                                                       distance_unit="metres"))
    scene, k = sampler.episodes("train")[0]
    s = sampler.sample(scene, k, 0, 20)
    from flona.planning.paths import path_length

    # along the path (frames 0.045 m apart along it; chords at its bends are a little shorter)
    along = path_length(sampler.trajectory(scene, k)[:21, :2])
    assert s["distance"] == pytest.approx(along, rel=1e-5)
    assert along == pytest.approx(20 * 0.045, rel=1e-2)


def test_shards_are_disjoint_and_complete(micro_world, cfg):
    stream = SegmentStream(FloNaDataset(micro_world), cfg, "train", segments_per_episode=2, seed=0)
    parts = [stream.owned_episodes(rank, 2, worker, 2) for rank in range(2) for worker in range(2)]
    flat = np.concatenate(parts)
    assert set(flat.tolist()) == set(range(len(stream.episode_keys)))
    # wrap-around padding: every rank draws from as many episodes (even with more ranks than episodes),
    # so DDP ranks run the same number of steps
    n = len(stream.episode_keys)
    assert [len(stream.owned_episodes(r, n + 1, 0, 1)) for r in range(n + 1)] == [1] * (n + 1)


def test_validation_set_is_fixed(micro_world, cfg):
    a, b = FixedSegments(FloNaDataset(micro_world), cfg, "val", 5, seed=3), FixedSegments(FloNaDataset(micro_world), cfg, "val", 5, seed=3)
    assert a.items == b.items
    assert np.array_equal(a[2]["obs_images"], b[2]["obs_images"])


def test_pose_noise_moves_the_inputs_not_the_labels(micro_world):
    """data.pose_noise_std: training inputs are built from a pose shifted by seeded Gaussian noise; the labels
    stay the true robot-frame motion; validation keeps the true pose; without noise nothing changes."""
    from flona.data.inputs import InputConfig

    def first(std):
        c = SegmentConfig(context_size=3, horizon=8, image_size=32, inputs=InputConfig(condition="relative"),
                          pose_noise_std=std)
        stream = SegmentStream(FloNaDataset(micro_world), c, "train", segments_per_episode=2, seed=0)
        return next(iter(stream)), FixedSegments(FloNaDataset(micro_world), c, "val", 2, seed=3)[0]

    clean, clean_val = first(0.0)
    noisy, noisy_val = first(0.5)
    again, _ = first(0.5)
    shift = noisy["position"] - clean["position"]
    assert 0.0 < np.linalg.norm(shift) and np.array_equal(noisy["position"], again["position"])  # seeded
    assert np.allclose(noisy["heading_point"] - clean["heading_point"], shift, atol=1e-5)
    assert not np.allclose(noisy["goal_vector"], clean["goal_vector"])  # the goal as seen from the shifted pose
    assert np.array_equal(noisy["waypoints"], clean["waypoints"]) and noisy["yaw"] == clean["yaw"]
    assert all(np.array_equal(noisy_val[k], clean_val[k]) for k in clean_val)
    with pytest.raises(ValueError, match="pose_noise_std"):
        SegmentConfig(pose_noise_std=-0.1)


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="distance_unit"):
        SegmentConfig(distance_unit="miles")
    with pytest.raises(ValueError, match="goal_max_offset"):
        SegmentConfig(horizon=32, goal_max_offset=10)


def test_released_data_trains(released_pair, capsys):
    """The 96 px copy of the released data: floor 0 and floor 1 scenes, its floor plans from map.png; it has no
    val split, so one of its two train scenes is held out (data.val_scenes=auto), said so."""
    dm = FloNaDataModule(str(released_pair[1]), horizon=8, image_size=32, batch_size=4, num_workers=0, val_samples=4)
    held = [s.name for s in dm.dataset.scenes("val")]
    assert len(held) == 1 and "has no val split: validating on 1 of its 2 train scenes" in capsys.readouterr().out
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    assert batch["obs_images"].shape == (4, 4, 3, 32, 32) and batch["waypoints"].shape == (4, 8, 2)
    ds = FloNaDataset(released_pair[1])
    (trained,) = {"Beach_0", "Beach_1"} - set(held)
    plan = torch.from_numpy(prepare_image(ds.map(trained), 32, square="pad"))
    assert all(torch.equal(p, plan) for p in batch["floor_plan"])  # the only scene left to train on
    val = next(iter(dm.val_dataloader()))
    assert val["floor_plan"].shape == (4, 3, 32, 32) and torch.isfinite(val["goal"]).all()
    steps = torch.linalg.norm(val["waypoints"].diff(dim=1), dim=-1)
    assert torch.allclose(steps, torch.full_like(steps, 0.045), atol=1e-5)  # 0.045 m apart, as recorded
    named = FloNaDataModule(str(released_pair[1]), horizon=8, image_size=32, num_workers=0, val_scenes=["Beach_1"])
    assert [s.name for s in named.dataset.scenes("train")] == ["Beach_0"]
    assert [s.name for s in named.dataset.scenes("val")] == ["Beach_1"]


@pytest.mark.parametrize("overrides, match", [
    ({"val_split": "test"}, "never read the test scenes"),
    ({"train_split": "test"}, "never read the test scenes"),
    ({"val_split": "train"}, "both 'train'"),
    ({"val_scenes": ["Adrian_0"]}, "must name distinct train scenes"),
    ({"val_scenes": ["Beach_0", "Beach_1"]}, "leaving some to train on"),
    ({"val_scenes": 2}, "hold out at least 1 and leave at least 1"),
    ({"val_scenes": "some"}, "'auto', a number of scenes or a list"),
])
def test_validation_never_reads_the_test_scenes(released_pair, overrides, match):
    with pytest.raises(ValueError, match=match):
        FloNaDataModule(str(released_pair[1]), horizon=8, image_size=32, num_workers=0, check=False, **overrides)


def test_a_world_with_a_val_split_validates_on_it(micro_world):
    dm = FloNaDataModule(str(micro_world), horizon=8, image_size=32, num_workers=0, val_samples=4)
    assert dm.dataset.holdout == () and {s for s, *_ in FixedSegments(dm.dataset, dm.cfg, "val", 4, 0).items} == \
        {s.name for s in dm.dataset.scenes("val")}
    with pytest.raises(ValueError, match="has a val split of its own"):
        FloNaDataModule(str(micro_world), horizon=8, image_size=32, num_workers=0, val_scenes=1)
