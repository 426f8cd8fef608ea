import json
from types import SimpleNamespace

import lightning as L
import numpy as np
import pytest
import torch

from conftest import RELEASED_FLOORS, released_maps, released_trajectory
from flona.config import compose
from flona.data.episodes import trajectory_yaws
from flona.data.reader import FloNaDataset
from flona.data.transforms import IMAGENET_MEAN, IMAGENET_STD, prepare_image
from flona.errors import CheckpointError, ConfigError
from flona.evaluation.comparison import compare_localizations
from flona.evaluation.episode import EpisodeSpec
from flona.evaluation.pose_sources import make_pose_source
from flona.localization import F3LocLocalizer, LocalizerDataModule, RayCaster, floorplan_depths, relative_motion
from flona.localization.checkpoint import TableSpec, TrainedLocalizer, load_localizer
from flona.localization.evaluation import evaluate_localizer, evaluate_localizer_from_config
from flona.evaluation.localizer_pose import LocalizerPose
from flona.map_frame import MapFrame

TINY_NET = dict(backbone="test_resnet", num_bins=16, embed_dim=32, num_heads=4)


class PerfectDepth(F3LocLocalizer):
    """A localizer whose 'network' returns the exact floor-plan depths of ``self.pose`` (set by the test)."""

    def __init__(self, caster: RayCaster, fov: float):
        super().__init__(num_columns=40, fov=fov, **TINY_NET)
        self.caster, self.pose = caster, None

    def predict_depths_eval(self, images):
        depths = floorplan_depths(self.caster, self.pose[None], 40, self.hparams.fov)
        return torch.from_numpy(depths).expand(len(images), -1)


def tagged_frames(monkeypatch):
    """Make every dataset frame unique: its top-left pixel carries (trajectory, frame index)."""
    read = FloNaDataset.frame

    def frame(self, name, k, i):
        image = read(self, name, k, i).copy()
        image[0, 0] = (k, i // 256, i % 256)
        return image

    monkeypatch.setattr(FloNaDataset, "frame", frame)


class OracleDepth(F3LocLocalizer):
    """The exact floor-plan depths of the (tagged) dataset frames it is shown, looked up by their pixels."""

    def __init__(self, reader: FloNaDataset, name: str, size: int, fov: float):
        super().__init__(num_columns=40, fov=fov, **TINY_NET)
        caster = RayCaster(reader.floor_plan(name), reader.map_frame(name), 20.0)
        self.depths = {}
        for k in reader.trajectory_ids(name):
            poses, _ = episode(reader, name, k)
            for i, label in enumerate(floorplan_depths(caster, poses, 40, fov)):
                self.depths[prepare_image(reader.frame(name, k, i), size).tobytes()] = label

    def predict_depths_eval(self, images):
        return torch.from_numpy(np.stack([self.depths[im.numpy().tobytes()] for im in images]))


def first_test_scene(root):
    reader = FloNaDataset(root)
    return reader, reader.scenes("test")[0].name


def episode(reader, name, k):
    traj = reader.trajectory(name, k)
    poses = np.column_stack([traj[:, :2], trajectory_yaws(traj)])
    return poses, EpisodeSpec(name, k, tuple(poses[0]), tuple(traj[-1, :2]), 1.0)


@pytest.fixture(scope="module")
def plain_world(tmp_path_factory):
    """The micro world with the paper's expert paths (no clearance, no off-path episodes): the filter tests
    below were sized on them. With clearance paths its first test trajectory passes a spot where the
    perfect-depth filter flips to a symmetric pose for two steps of the second half."""
    from conftest import world_cfg
    from flona.data.generation import generate_world

    root = tmp_path_factory.mktemp("plain_world")
    generate_world(root, world_cfg(["world.episodes.clearance=0", "world.episodes.recovery_per_episode=0"]),
                   seed=0, workers=1, show_progress=False)
    return root


@pytest.fixture(scope="module")
def perfect(plain_world):
    reader, name = first_test_scene(plain_world)
    stub = PerfectDepth(RayCaster(reader.floor_plan(name), reader.map_frame(name), 20.0), fov=45.0)
    return reader, name, stub, TrainedLocalizer(stub, 32, TableSpec())


def follow(source, stub, reader, name, k, every=4):
    """Estimates along trajectory k (every ``every``-th frame): position errors (m), yaw errors (deg)."""
    poses, spec = episode(reader, name, k)
    source.reset(spec)
    dist, dyaw = [], []
    for i in range(0, len(poses), every):
        stub.pose = poses[i]
        x, y, yaw = source.estimate(*poses[i], reader.frame(name, k, i))
        dist.append(np.hypot(x - poses[i, 0], y - poses[i, 1]))
        dyaw.append(np.degrees(abs((yaw - poses[i, 2] + np.pi) % (2 * np.pi) - np.pi)))
    return np.array(dist), np.array(dyaw)


def test_filter_with_perfect_depths_tracks_the_true_pose(perfect, plain_world):
    reader, name, stub, loaded = perfect
    source = LocalizerPose(loaded, root=plain_world)
    assert source.uses_images
    for k in reader.trajectory_ids(name):
        dist, dyaw = follow(source, stub, reader, name, k)
        late = slice(len(dist) // 2, None)
        assert dist[late].max() < 0.3 and dyaw[late].max() < 15, (k, dist, dyaw)
    started = LocalizerPose(loaded, init="start", init_std=[0.3, 0.2], scenes={name: (reader.floor_plan(name),
                                                                                     reader.map_frame(name))})
    dist, _ = follow(started, stub, reader, name, 0)
    assert dist.max() < 0.3


def test_forks_in_lockstep_match_separate_runs(perfect, plain_world):
    reader, name, stub, loaded = perfect
    source = LocalizerPose(loaded, root=plain_world, odometry_noise=[0.05, 0.02], seed=3)
    ids = reader.trajectory_ids(name)[:2]
    alone = [follow(source.fork(), stub, reader, name, k, every=8)[0] for k in ids]
    forks = [source.fork() for _ in ids]
    runs = [episode(reader, name, k) for k in ids]
    for f, (_, spec) in zip(forks, runs):
        f.reset(spec)
    steps = min(len(p) for p, _ in runs)
    together = [[], []]
    for i in range(0, steps, 8):  # interleaved estimates of two episodes
        for j, (f, (poses, _)) in enumerate(zip(forks, runs)):
            stub.pose = poses[i]
            x, y, _ = f.estimate(*poses[i], reader.frame(name, ids[j], i))
            together[j].append(np.hypot(x - poses[i, 0], y - poses[i, 1]))
    for j in range(2):
        assert np.allclose(together[j], alone[j][:len(together[j])])
    assert forks[0].localizer is source.localizer  # the network is shared


def test_single_mode_and_bad_input(perfect, plain_world):
    reader, name, stub, loaded = perfect
    source = LocalizerPose(loaded, mode="single", root=plain_world)
    with pytest.raises(RuntimeError, match="before reset"):
        source.estimate(0.0, 0.0, 0.0, np.zeros((32, 32, 3), np.uint8))
    dist, _ = follow(source, stub, reader, name, 0, every=40)
    assert dist[0] < 0.3  # the start of this trajectory is unambiguous
    with pytest.raises(ValueError, match="frame"):
        source.estimate(0.0, 0.0, 0.0, None)
    with pytest.raises(ValueError, match="pose.mode"):
        LocalizerPose(loaded, mode="kalman", root=plain_world)
    with pytest.raises(ValueError, match="pose.odometry_noise"):
        LocalizerPose(loaded, odometry_noise=[-0.1, 0.0], root=plain_world)


def test_frames_between_estimates_are_filter_steps_at_their_odometry(plain_world, monkeypatch):
    tagged_frames(monkeypatch)
    reader, name = first_test_scene(plain_world)
    size = reader.frame(name, 0, 0).shape[0]
    loaded = TrainedLocalizer(OracleDepth(reader, name, size, fov=45.0), size, TableSpec())
    poses, spec = episode(reader, name, 0)
    stepped, between = LocalizerPose(loaded, root=plain_world), LocalizerPose(loaded, root=plain_world,
                                                                              frames_between=3)
    stepped.reset(spec)
    between.reset(spec)
    for t in (0, 4, 8):
        stepped.estimate(*poses[t], reader.frame(name, 0, t))
    views = [(tuple(poses[t]), reader.frame(name, 0, t)) for t in (0, 4, 8)]
    assert between.estimate(*poses[12], reader.frame(name, 0, 12), between=views) == \
        stepped.estimate(*poses[12], reader.frame(name, 0, 12))
    # handed more frames than it asks for (another reader of the rollout asked for more): the last ones only
    fewer, alone = LocalizerPose(loaded, root=plain_world, frames_between=2), LocalizerPose(loaded, root=plain_world)
    for source in (fewer, alone):
        source.reset(spec)
        source.estimate(*poses[0], reader.frame(name, 0, 0))
    for t in (4, 8):
        alone.estimate(*poses[t], reader.frame(name, 0, t))
    assert fewer.estimate(*poses[12], reader.frame(name, 0, 12), between=views) == \
        alone.estimate(*poses[12], reader.frame(name, 0, 12))
    assert np.array_equal(fewer._filter.log_belief, alone._filter.log_belief)  # the same steps, not only the argmax
    with pytest.raises(ValueError, match="frames_between"):
        LocalizerPose(loaded, mode="single", frames_between=2, root=plain_world)
    # fused mode: each estimate matches its frame with those of the last fuse_frames - 1 estimates
    fused = LocalizerPose(loaded, mode="fused", fuse_frames=2, root=plain_world)
    fused.reset(spec)
    for t in (0, 8):
        fused.estimate(*poses[t], reader.frame(name, 0, t))
    matcher = fused.matcher(name)
    depths = loaded.model.predict_depths_eval(torch.from_numpy(np.stack(
        [prepare_image(reader.frame(name, 0, t), size, square="crop") for t in (16, 8)]))).numpy()
    relative = np.stack([relative_motion(poses[16], poses[t]) for t in (16, 8)])
    assert np.allclose(fused.estimate(*poses[16], reader.frame(name, 0, 16)), matcher.localize_fused(depths, relative))


def test_rollout_with_the_localizer_pose_in_lockstep(perfect, plain_world):
    from flona.evaluation.agents import LocAStarAgent
    from flona.evaluation.protocol import RolloutProtocol
    from flona.evaluation.rollout import SceneAssets, run_episodes
    from flona.scenes import Scene
    from flona.sim.camera import CameraConfig

    reader, name, stub, loaded = perfect
    meta = reader.scene_meta(name)
    assets = SceneAssets(Scene.from_dict(meta["scene"]), reader.floor_plan(name), reader.trav_map(name),
                         reader.map_frame(name))
    episodes = [EpisodeSpec(name, e["traj"], (*e["start"], e["start_yaw"]), tuple(e["goal"]),
                            e["shortest_path_length"]) for e in reader.test_episodes(name)]
    errors = []

    class Oracle(LocalizerPose):  # tells the stub network the pose of the frame it is about to see
        def estimate(self, x, y, yaw, image, between=()):
            assert image.shape == (meta["camera"]["resolution"],) * 2 + (3,) and image.dtype == np.uint8
            stub.pose = np.array([x, y, yaw])
            est = super().estimate(x, y, yaw, image)
            errors.append(np.hypot(est[0] - x, est[1] - y))
            return est

    results = run_episodes(LocAStarAgent(), Oracle(loaded, root=plain_world), episodes, {name: assets},
                           RolloutProtocol(), CameraConfig(**meta["camera"]), batch_size=2)
    assert len(results) == len(episodes) and len(errors) > len(episodes)
    assert np.median(errors) < 0.2 and any(r.end_reason == "reached" for r in results)


def test_missing_checkpoint_names_the_config_key(micro_world, tmp_path):
    cfg = compose("train", ["pose=localizer", f"data.root={micro_world}", f"paths.data_dir={tmp_path}"])
    assert cfg.pose.checkpoint is None and cfg.pose.mode == "fused"
    with pytest.raises(ValueError, match="pose.checkpoint is required"):
        make_pose_source(cfg.pose)
    cfg.pose.checkpoint = str(tmp_path / "missing.ckpt")
    with pytest.raises(CheckpointError, match="pose.checkpoint.*missing.ckpt"):
        make_pose_source(cfg.pose)


def test_registered_pose_source_loads_a_checkpoint(micro_world, tmp_path):
    torch.manual_seed(0)
    model = F3LocLocalizer(num_columns=8, fov=45.0, **TINY_NET)
    path = tmp_path / "loc.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams),
                "datamodule_hyper_parameters": {"image_size": 32, "table_cell": 0.2}}, path)
    loaded = load_localizer(path)
    assert loaded.image_size == 32 and loaded.table.cell == 0.2 and not loaded.model.training
    source = make_pose_source({"name": "localizer", "checkpoint": str(path), "root": str(micro_world),
                               "table_cache_dir": str(tmp_path / "tables")})
    assert isinstance(source, LocalizerPose) and source.image_size == 32
    reader, name = first_test_scene(micro_world)
    poses, spec = episode(reader, name, 0)
    source.reset(spec)
    x, y, yaw = source.estimate(*poses[0], reader.frame(name, 0, 0))
    assert np.isfinite([x, y, yaw]).all() and list(tmp_path.glob("tables/*_raytable_*.npy"))


def test_evaluation_with_perfect_depths_tracks_the_sequences(plain_world, tmp_path, monkeypatch):
    tagged_frames(monkeypatch)
    reader, name = first_test_scene(plain_world)
    size = reader.frame(name, 0, 0).shape[0]
    oracle = OracleDepth(reader, name, size, fov=45.0)
    assert len(oracle.depths) == sum(len(reader.trajectory(name, k)) for k in reader.trajectory_ids(name))
    loaded = TrainedLocalizer(oracle, size, TableSpec())
    metrics = evaluate_localizer(loaded, plain_world, tmp_path, frames_per_scene=40, sequence_length=30,
                                 num_sequences=12, sequence_stride=4, temperature=4.0, seed=1)
    assert metrics["depth_l1_m"] < 0.01  # frames, poses and labels line up
    assert metrics["sequential"]["sequences"] == 12 and metrics["temperature"] == 4.0
    assert metrics["sequential"]["final"] >= 90
    single, chance = metrics["single_frame"], metrics["random_floor"]
    assert single["recall_1m_30deg"] > 30 and single["recall_1m"] > chance["recall_1m"] + 20
    # the network here is the oracle, so the oracle rows repeat the network's
    oracle = metrics["oracle"]
    for key, value in single.items():
        assert oracle["single_frame"][key] == pytest.approx(value, abs=5.0), key
    assert oracle["sequential"]["final"] >= 90
    fused = metrics["fused"]  # 6 frames, 12 apart, at their true relative poses
    assert fused["frames"] == 6 and fused["single_frame"] == fused["oracle"]
    assert fused["single_frame"]["recall_1m"] >= single["recall_1m"]
    curve = metrics["recall_curve"]
    i = curve["thresholds_m"].index(1.0)
    assert curve["network"][i] == single["recall_1m"] and curve["random"][i] == chance["recall_1m"]
    assert all(np.diff(curve["oracle"]) >= 0)
    # every frame's errors, for paired comparisons: the same frames compared with themselves tie
    rows = [r.split(",") for r in (tmp_path / "localization_frames.csv").read_text().splitlines()]
    errors = np.array([float(r[rows[0].index("pred_error_m")]) for r in rows[1:]])
    assert len(errors) == metrics["frames"] and 100 * np.mean(errors < 1.0) == pytest.approx(single["recall_1m"])
    table = compare_localizations(tmp_path, tmp_path)
    assert f"| pred | 1 m | {single['recall_1m']:.1f} [" in table and "| fused | 0.5 m |" in table
    assert all(line.endswith("| 0 | 0 | 1 |") for line in table.splitlines()[4:])
    other = tmp_path / "other"
    evaluate_localizer(loaded, plain_world, other, frames_per_scene=8, sequence_length=2, num_sequences=1, seed=2)
    with pytest.raises(ConfigError, match="different frames"):
        compare_localizations(tmp_path, other)


@pytest.mark.slow
def test_evaluate_localizer_on_a_tiny_checkpoint(micro_world, tmp_path):
    torch.manual_seed(0)
    dm = LocalizerDataModule(micro_world, image_size=32, batch_size=4, num_workers=0, columns=8,
                             max_train_frames=8, max_val_frames=4)
    model = F3LocLocalizer(num_columns=8, fov=45.0, val_localize_frames=0, **TINY_NET)
    trainer = L.Trainer(max_steps=2, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0)
    trainer.fit(model, datamodule=dm)
    ckpt = tmp_path / "tiny.ckpt"
    trainer.save_checkpoint(ckpt)
    out = tmp_path / "eval"
    metrics = evaluate_localizer(ckpt, micro_world, out, frames_per_scene=6, sequence_length=12, num_sequences=2,
                                 sequence_stride=1, cache_dir=tmp_path / "tables", seed=0)
    assert metrics["image_size"] == 32 and metrics["frames"] == 6
    assert set(metrics["random_floor"]) == {"recall_0.1m", "recall_0.5m", "recall_1m", "recall_1m_30deg"}
    assert all(0 <= v <= 100 for v in metrics["random_floor"].values())
    assert len(metrics["sequential"]["success"]) == 12 and metrics["sequential"]["sequences"] == 2
    assert json.loads((out / "localization_metrics.json").read_text()) == metrics
    table = (out / "localization.md").read_text()
    assert "uniform random pose on the floor" in table and "| 4.7 | 28.6 | 36.6 | 35.1 |" in table
    for figure in ("localization_sequential.png", "localization_recall.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
    assert "oracle: exact floor-plan depths" in table and len(metrics["oracle"]["sequential"]["success"]) == 12
    again = evaluate_localizer(ckpt, micro_world, tmp_path / "again", frames_per_scene=6, sequence_length=12,
                               num_sequences=2, cache_dir=tmp_path / "tables", seed=0)
    assert again["single_frame"] == metrics["single_frame"] and again["random_floor"] == metrics["random_floor"]
    cfg = compose("train", ["+experiment=f3loc", f"data.root={micro_world}", f"ckpt_path={ckpt}",
                            f"data.table_cache_dir={tmp_path / 'tables'}", "data.image_size=32",
                            "+localization={frames_per_scene: 4, sequence_length: 8, num_sequences: 1}"])
    from_cfg = evaluate_localizer_from_config(cfg, tmp_path / "cfg")
    assert from_cfg["frames"] == 4 and from_cfg["sequential"]["steps"] == 8
    with pytest.raises(ValueError, match="sequence_length"):
        evaluate_localizer(ckpt, micro_world, out, sequence_length=10_000, frames_per_scene=1,
                           cache_dir=tmp_path / "tables")


class HandMadeDepth(F3LocLocalizer):
    """Exact floor-plan depths of the frames of the released data by hand, from its own geometry (not the
    reader's): frame i of trajectory k of the n-th floor is the uniform colour (k, i, n)."""

    def __init__(self):
        super().__init__(num_columns=40, fov=45.0, **TINY_NET)
        self.floors = [(name, RayCaster(released_maps(side, wall, box)[0], MapFrame(side, side), 20.0))
                       for name, (_, side, wall, box, _) in RELEASED_FLOORS.items()]

    def predict_depths_eval(self, images):
        depths = []
        for image in images:
            k, i, n = np.rint((image[:, 0, 0].numpy() * IMAGENET_STD + IMAGENET_MEAN) * 255).astype(int)
            name, caster = self.floors[n]
            traj = released_trajectory(name, k)
            pose = np.array([[*traj[i, :2], trajectory_yaws(traj)[i]]])
            depths.append(floorplan_depths(caster, pose, 40, 45.0, self.hparams.d_min, self.hparams.d_max)[0])
        return torch.from_numpy(np.stack(depths))


def test_localizer_evaluates_on_the_released_data(released_pair, tmp_path):
    """Floors 0 and 1 of one scene: the maps the reader finds are the ones the frames were taken in."""
    loc = TrainedLocalizer(HandMadeDepth(), 32, TableSpec())
    metrics = evaluate_localizer(loc, released_pair[1], tmp_path, frames_per_scene=8, sequence_length=8,
                                 num_sequences=2, sequence_stride=1, seed=0)
    assert metrics["scenes"] == ["Adrian_0", "Adrian_1"] and metrics["frames"] == 16
    assert metrics["depth_l1_m"] < 1e-6  # the inner walls of the two floors differ: the wrong map would show
    assert metrics["sequential"]["sequences"] == 2 and (tmp_path / "localization_metrics.json").is_file()


def test_sensor_scores_by_hand():
    from flona.localization.obstacle_evaluation import sensor_scores

    walls = np.array([[5.0, 5.0, 2.0, 2.0, 5.0]])   # columns 2, 3 look at a plan wall 2 m away
    truth = np.array([[0.8, 2.5, 2.0, 2.0, 5.0]])   # furniture at 0.8 and 2.5 m in columns 0, 1
    pred = np.array([[1.2, 2.6, 1.5, 2.0, 5.0]])    # both seen (0.4 and 0.1 m too far), a false one on a wall
    s = sensor_scores(pred, truth, walls, seen_range=3.0, plan_margin=0.3)
    assert s["true_sightings"] == 2 and s["plan_wall_columns"] == 2
    assert s["recall"] == 100 and s["recall_within_m"]["1"] == 100
    assert s["recall_placed_within_m"] == {"0.25": 50.0, "0.5": 100.0}
    assert s["false_on_plan_walls"] == 50 and s["false_on_all"] == pytest.approx(100 / 3)
    assert s["placement_error_m"]["median"] == pytest.approx(0.25)
    assert s["read_too_near"] == 25  # the wall of column 2, of the 4 columns with anything within 3 m
    with pytest.raises(ValueError, match="differ"):
        sensor_scores(pred[:, :3], truth, walls, 3.0, 0.3)
    assert s["recall_by_kind"] is None  # no kinds given (official data)
    pred[0, 1] = 4.0  # the sighting at 2.5 m missed: the chair's recall drops, the table's stays
    kinds = np.array([["table", "chair", "other", "other", "other"]])
    by_kind = sensor_scores(pred, truth, walls, 3.0, 0.3, kinds)["recall_by_kind"]
    assert by_kind == {"chair": {"sightings": 1, "recall": 0.0}, "table": {"sightings": 1, "recall": 100.0}}


def test_furniture_kinds_name_the_part_a_point_lies_on():
    from flona.localization.obstacle_evaluation import furniture_kinds
    from flona.scenes import Box, Part

    table = Part("table_3", "furniture", (0, 0, 0, 1), [Box((1.0, 0.0, 0.7), (1.0, 0.6, 0.04)),
                                                          Box((0.55, 0.25, 0.35), (0.05, 0.05, 0.7))])
    chair = Part("chair_12", "furniture", (0, 0, 0, 1), [Box((-1.0, 0.0, 0.4), (0.4, 0.4, 0.04))])
    wall = Part("walls_0", "wall", (0, 0, 0, 1), [Box((0.0, 2.0, 1.3), (4.0, 0.1, 2.6))])
    scene = SimpleNamespace(parts=[wall, table, chair])
    points = np.array([[1.2, 0.1], [0.52, 0.27], [-0.82, 0.0], [0.0, 2.0], [0.0, -1.0]])
    assert furniture_kinds(scene, points).tolist() == ["table", "table", "chair", "other", "other"]


class TraversabilityOracle(F3LocLocalizer):
    """The exact traversability depths (furniture included) of the (tagged) dataset frames it is shown."""

    def __init__(self, reader: FloNaDataset, size: int, fov: float):
        super().__init__(num_columns=40, fov=fov, **TINY_NET)
        self.depths = {}
        for entry in reader.scenes("test"):
            caster = RayCaster(reader.trav_map(entry.name), reader.map_frame(entry.name), 20.0)
            for k in reader.trajectory_ids(entry.name):
                poses, _ = episode(reader, entry.name, k)
                for i, label in enumerate(floorplan_depths(caster, poses, 40, fov)):
                    self.depths[prepare_image(reader.frame(entry.name, k, i), size).tobytes()] = label

    def predict_depths_eval(self, images):
        return torch.from_numpy(np.stack([self.depths[im.numpy().tobytes()] for im in images]))


def test_a_perfect_obstacle_sensor_scores_full_recall_and_no_false_sightings(micro_world, tmp_path, monkeypatch):
    from flona.evaluation.route_memory import NetworkObstacles, PolicyObstacles
    from flona.localization.obstacle_evaluation import evaluate_obstacle_sensor

    tagged_frames(monkeypatch)
    reader = FloNaDataset(micro_world)
    size = reader.frame(reader.scenes("test")[0].name, 0, 0).shape[0]
    oracle = TrainedLocalizer(TraversabilityOracle(reader, size, 45.0), size, TableSpec(), "traversability")
    metrics = evaluate_obstacle_sensor(NetworkObstacles(oracle), micro_world, tmp_path, frames_per_scene=40, seed=0)
    s = metrics["scores"]
    assert s["true_sightings"] > 0, "the micro world's test frames should see some furniture"
    assert s["recall"] == 100 and s["false_on_plan_walls"] == 0 and s["false_on_all"] == 0
    assert abs(s["placement_error_m"]["median"]) < 1e-3 and metrics["depth_l1_m"] < 1e-3
    assert json.loads((tmp_path / "obstacle_sensor_metrics.json").read_text()) == metrics
    assert "recall of true sightings | 100.0" in (tmp_path / "obstacle_sensor.md").read_text()
    by_kind = s["recall_by_kind"]  # the micro world names its parts: every true sighting is of a kind
    assert by_kind and all(v["recall"] == 100 for v in by_kind.values())
    assert sum(v["sightings"] for v in by_kind.values()) == s["true_sightings"] and "other" not in by_kind
    with pytest.raises(ValueError, match="sees no furniture"):  # a localizer of the floor plan
        NetworkObstacles(TrainedLocalizer(oracle.model, size, TableSpec()))
    with pytest.raises(ValueError, match="90 deg"):  # a sensor of another camera
        evaluate_obstacle_sensor(PolicyObstacles(SimpleNamespace(obstacle_columns=4), 90.0), micro_world, tmp_path)
