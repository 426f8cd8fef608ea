"""``flona.evaluate``: both kinds of agent end to end, the files of DESIGN 1.4, resume, reproducibility, the
callback, the report."""

import json
from types import SimpleNamespace

import lightning as L
import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from flona.callbacks import RolloutEvaluation
from flona.config import compose
from flona.data.reader import FloNaDataset
from flona.evaluate import evaluate
from flona.evaluation.route_memory import NetworkObstacles
from flona.evaluation.results import recompute_metrics
from flona.localization import F3LocLocalizer
from flona.report import main as report_main
from flona.train import train
from test_localizer_integration import TINY_NET
from test_train import TINY_MODEL


def eval_cfg(run_dir, root, *overrides):
    return compose("evaluate", [f"data.root={root}", f"run_dir={run_dir}", "evaluation.progress=false",
                                "evaluation.plots=2", *overrides])


@pytest.fixture(scope="module")
def tiny_checkpoint(micro_world, tmp_path_factory):
    run = tmp_path_factory.mktemp("tiny_policy")
    train(compose("train", ["+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}", f"run_dir={run}",
                            "trainer.max_epochs=1"]))
    return run / "checkpoints" / "last.ckpt"


def random_policy(experiment, root):
    """A randomly initialised tiny FloDiff of ``experiment``."""
    torch.manual_seed(0)
    return instantiate(compose("train", [f"+experiment={experiment}", *TINY_MODEL, f"data.root={root}"]).model)


@pytest.fixture(scope="module")
def random_checkpoints(micro_world, tmp_path_factory):
    """Checkpoints of randomly initialised tiny models: loc_gt and naive FloDiff, and a localizer."""
    out = tmp_path_factory.mktemp("random_models")
    paths = {}
    for experiment in ("loc_gt", "naive"):
        model = random_policy(experiment, micro_world)
        paths[experiment] = out / f"{experiment}.ckpt"
        torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams),
                    "pytorch-lightning_version": L.__version__}, paths[experiment])
    localizer = F3LocLocalizer(num_columns=8, fov=45.0, **TINY_NET)
    paths["localizer"] = out / "localizer.ckpt"
    torch.save({"state_dict": localizer.state_dict(), "hyper_parameters": dict(localizer.hparams),
                "datamodule_hyper_parameters": {"image_size": 32, "table_cell": 0.2}}, paths["localizer"])
    return paths


def _check_outputs(run_dir, metrics, n):
    assert metrics["episodes"] == n and set(metrics["sr"]) == {"0.25", "0.3", "0.35"}
    assert set(metrics["sr"]["0.3"]) == {"0", "1", "10", "30", "50", "inf"}
    assert metrics["metrics_config"]["spl_length"] == "geodesic" and metrics["metrics_config"]["collision_rule"] == "paper"
    assert set(metrics["sr_ci_scene"]["0.3"]) == set(metrics["sr"]["0.3"]) and "mean_collisions_ci" in metrics
    records = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == n and {"scene", "traj", "goal", "shortest_path_length", "expert_path_length",
                                  "path_length", "collisions", "final_distance", "end_reason"} <= set(records[0])
    for r in records:  # SPL's l, the geodesic, is no longer than the expert's path (up to the grids' rounding)
        assert 0 < r["shortest_path_length"] <= r["expert_path_length"] + 0.05
    for r in records:
        states = np.loadtxt(run_dir / "trajectories" / f"{r['scene']}_traj_{r['traj']}.txt", ndmin=2)
        assert states.shape[1] == 5 and set(np.unique(states[:, 4])) <= {0.0, 1.0}
    saved = json.loads((run_dir / "metrics.json").read_text())
    assert recompute_metrics(run_dir) == saved == json.loads(json.dumps(metrics))
    assert (run_dir / "metrics.md").is_file() and (run_dir / "plots" / "episodes.png").is_file()


def test_loc_astar_evaluates_and_resumes(micro_world, tmp_path):
    metrics = evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_astar_gt", "logger=[csv,tensorboard]"))
    _check_outputs(tmp_path, metrics, 6)  # 6 pairs in the test scene (3 with frames)
    assert "rollout/sr/tau_d=0.3/tau_c=50" in (tmp_path / "csv" / "metrics.csv").read_text()
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    stamp = (tmp_path / "episodes.jsonl").stat().st_mtime_ns
    assert evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_astar_gt", "logger=[csv,tensorboard]")) == metrics
    assert (tmp_path / "episodes.jsonl").stat().st_mtime_ns == stamp  # nothing was run again
    with pytest.raises(ValueError, match="another evaluation"):
        evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_noisy", "agent=loc_astar"))


def test_flodiff_checkpoint_evaluates(micro_world, tiny_checkpoint, tmp_path):
    args = ["+experiment=loc_gt", f"ckpt_path={tiny_checkpoint}", "evaluation.num_samples=1",
            "evaluation.max_episodes=2", "evaluation.sampler=ddim"]
    metrics = evaluate(eval_cfg(tmp_path, micro_world, *args, "evaluation.diffusion_steps=4"))
    _check_outputs(tmp_path, metrics, 2)
    assert report_main([str(tmp_path)]) == 0
    record = json.loads((tmp_path / "evaluation.json").read_text())
    assert (record["sampler"], record["diffusion_steps"], record["threads"]) == ("ddim", 4, torch.get_num_threads())
    with pytest.raises(ValueError, match="another evaluation"):  # other sampling: not resumed
        evaluate(eval_cfg(tmp_path, micro_world, *args, "evaluation.diffusion_steps=5"))
    with pytest.raises(ValueError, match=r"evaluation.diffusion_steps must be an integer from 1 to .* \(10\)"):
        evaluate(eval_cfg(tmp_path / "bad", micro_world, *args, "evaluation.diffusion_steps=11"))
    threads = torch.get_num_threads()
    try:  # another thread count: other last float bits, so not resumed
        with pytest.raises(ValueError, match="another evaluation"):
            evaluate(eval_cfg(tmp_path, micro_world, *args, "evaluation.diffusion_steps=4",
                              f"evaluation.threads={threads + 1}"))
        assert torch.get_num_threads() == threads + 1
    finally:
        torch.set_num_threads(threads)
    with pytest.raises(ValueError, match="evaluation.threads must be a positive integer"):
        evaluate(eval_cfg(tmp_path / "bad", micro_world, *args, "evaluation.threads=0"))


def repeated_outputs(run_dir):
    """What must repeat between evaluations: the trajectory files' bytes, metrics.json, the episode records."""
    trajectories = {p.name: p.read_bytes() for p in (run_dir / "trajectories").iterdir()}
    records = sorted((run_dir / "episodes.jsonl").read_text().splitlines())  # written in the order episodes end
    return trajectories, (run_dir / "metrics.json").read_bytes(), records


POSE_SOURCES = {"gt": ["pose=gt"],
                "noisy": ["pose=noisy", "pose.noise_std=0.2", "pose.yaw_noise_std=0.1", "rollout=official"],
                "localizer": ["pose=localizer", "pose.odometry_noise=[0.05,0.05]"]}


@pytest.mark.slow
@pytest.mark.parametrize("pose", list(POSE_SOURCES))
@pytest.mark.parametrize("experiment", ["loc_gt", "naive"])
def test_evaluation_is_reproducible(experiment, pose, micro_world, random_checkpoints, tmp_path):
    """Twice the same, in batches of 1 with worker processes or of 8 without, interrupted and resumed: the
    same trajectories, metrics and records, byte for byte."""
    args = [f"+experiment={experiment}", f"ckpt_path={random_checkpoints[experiment]}", *POSE_SOURCES[pose],
            "evaluation.num_samples=2", "rollout.max_replans=5", "logger=none"]
    if pose == "localizer":
        args += [f"pose.checkpoint={random_checkpoints['localizer']}", f"pose.table_cache_dir={tmp_path / 'tables'}"]

    def run(name, *overrides):
        evaluate(eval_cfg(tmp_path / name, micro_world, *args, *overrides))
        return repeated_outputs(tmp_path / name)

    first = run("first", "evaluation.batch_size=8")
    trajectories = list(first[0].values())
    assert len(trajectories) == 6 and all(t.count(b"\n") > 20 for t in trajectories)  # 6 episodes, several plans
    assert run("again", "evaluation.batch_size=8") == first
    assert run("single", "evaluation.batch_size=1", "evaluation.workers=2") == first
    run("resumed", "evaluation.max_episodes=1")  # interrupted after one episode
    assert run("resumed", "evaluation.batch_size=8") == first


def test_rollout_callback_repeats_its_episodes_exactly(micro_world, tmp_path):
    callback = RolloutEvaluation(str(tmp_path), max_episodes=2, num_samples=2,
                                 protocol={"max_replans": 3}, pose={"name": "noisy", "noise_std": 0.2}, plots=0)
    policy = random_policy("loc_gt", micro_world)
    ds = FloNaDataset(micro_world)
    trainer = SimpleNamespace(datamodule=SimpleNamespace(dataset=ds))
    _, first = callback._rollouts(trainer, policy, 0)
    _, second = callback._rollouts(trainer, policy, 1)  # the same weights at another epoch
    assert repeated_outputs(first)[0] == repeated_outputs(second)[0]
    scenes = {json.loads(line)["scene"] for line in (first / "episodes.jsonl").read_text().splitlines()}
    assert scenes == {s.name for s in ds.scenes("val")}  # never the test scenes


def test_depth_camera_sees_what_is_in_view_and_the_oracle_also_what_is_below_it():
    """A pillar 1.05 m ahead on the left, a 0.3 m box 0.3-0.5 m ahead on the right: below a 90 deg camera's view
    at 0.85 m (its lowest ray is 0.35 m up at 0.5 m), so the depth camera sees the wall behind it, 2 m ahead."""
    from flona.scenes import Box, Part, Scene, map_frame_for, traversability_map
    from flona.scenes.layout import Layout, Rect, Room
    from flona.evaluation.route_memory import DepthCameraObstacles, OracleObstacles
    from flona.sim.camera import CameraConfig

    grey = (0.6, 0.6, 0.6, 1.0)
    walls = [Box((0.0, 2.05, 1.3), (4.2, 0.1, 2.6)), Box((0.0, -2.05, 1.3), (4.2, 0.1, 2.6)),
             Box((2.05, 0.0, 1.3), (0.1, 4.2, 2.6)), Box((-2.05, 0.0, 1.3), (0.1, 4.2, 2.6))]
    parts = [Part("floor", "floor", grey, [Box((0.0, 0.0, -0.05), (4.2, 4.2, 0.1))]),
             Part("walls", "wall", grey, walls),
             Part("pillar", "wall", grey, [Box((1.2, 0.8, 1.3), (0.3, 0.3, 2.6))]),
             Part("box", "furniture", (0.5, 0.2, 0.1, 1.0), [Box((0.4, -0.3, 0.15), (0.2, 0.4, 0.3))])]
    scene = Scene("Box_0", "small", 0, Layout(Rect(-2.1, -2.1, 2.1, 2.1), [Room(0, Rect(-2, -2, 2, 2))]), parts)
    frame = map_frame_for(scene)
    camera = CameraConfig(fov=90.0, resolution=64)
    sensor = DepthCameraObstacles({"Box_0": scene}, camera, columns=16)
    oracle = OracleObstacles({"Box_0": (traversability_map(scene, frame), frame)}, camera.fov, columns=16)
    obs = [SimpleNamespace(scene="Box_0", position=np.zeros(2), yaw=0.0)]
    seen, truth = sensor.distances(obs)[0], oracle.distances(obs)[0]
    ahead = np.cos(sensor.angles)  # distance along a column's ray = depth ahead / cos
    box = (sensor.angles < -0.25) & (sensor.angles > -0.5)  # columns through the box (right of the heading)
    pillar = (sensor.angles > 0.55) & (sensor.angles < 0.65)
    assert box.any() and pillar.any()
    np.testing.assert_allclose(truth[box] * ahead[box], 0.3, atol=0.03)  # the oracle: the box's near face
    np.testing.assert_allclose(seen[box] * ahead[box], 2.0, atol=0.03)  # the camera: the wall behind it
    np.testing.assert_allclose(seen[pillar] * ahead[pillar], 1.05, atol=0.05)  # in view: both see the pillar
    np.testing.assert_allclose(truth[pillar] * ahead[pillar], 1.05, atol=0.05)
    with pytest.raises(ValueError, match="evaluation.obstacles.band"):
        DepthCameraObstacles({"Box_0": scene}, camera, band=(1.0, 0.5))


def test_route_follower_with_a_network_obstacle_sensor(micro_world, tmp_path):
    """evaluation.obstacles.sensor=network: a column-depth network trained on traversability depths drives the
    route memory's sightings; one trained on floor-plan depths (a localizer) is refused, naming the key."""
    def saved(name, seed=0, columns=8, depth_map="traversability"):
        torch.manual_seed(seed)
        sensor = F3LocLocalizer(num_columns=columns, fov=45.0, **TINY_NET)
        torch.save({"state_dict": sensor.state_dict(), "hyper_parameters": dict(sensor.hparams),
                    "datamodule_hyper_parameters": {"image_size": 32, "depth_map": depth_map}}, tmp_path / name)
        return tmp_path / name

    paths = {"traversability": saved("traversability.ckpt"),
             "floor_plan": saved("floor_plan.ckpt", depth_map="floor_plan")}
    args = ["+experiment=route_gt", "evaluation.max_episodes=2", "evaluation.obstacles.sensor=network",
            "evaluation.look_first_view=45", "logger=none"]
    metrics = evaluate(eval_cfg(tmp_path / "run", micro_world, *args,
                                f"evaluation.obstacles.checkpoint={paths['traversability']}"))
    assert metrics["episodes"] == 2
    record = json.loads((tmp_path / "run" / "evaluation.json").read_text())
    assert record["obstacles"]["sensor"] == "network" and record["look_first_view"] == 45
    depth_args = [a.replace("=network", "=depth_camera") for a in args]  # the perfect depth camera instead
    assert evaluate(eval_cfg(tmp_path / "depth", micro_world, *depth_args))["episodes"] == 2
    with pytest.raises(ValueError, match="evaluation.obstacles.checkpoint=.*floor-plan depths"):
        evaluate(eval_cfg(tmp_path / "bad", micro_world, *args,
                          f"evaluation.obstacles.checkpoint={paths['floor_plan']}"))
    # a low quantile of the bins reads nearer than their mean; a quantile outside (0, 1) is refused
    frames = [SimpleNamespace(image=np.full((32, 32, 3), v, np.uint8)) for v in (40, 200)]
    mean = NetworkObstacles(paths["traversability"]).distances(frames)
    near = NetworkObstacles(paths["traversability"], quantile=0.1).distances(frames)
    assert near.shape == mean.shape == (2, 8) and (near < mean).all()
    with pytest.raises(ValueError, match="evaluation.obstacles.quantile"):
        NetworkObstacles(paths["traversability"], quantile=1.5)
    # an ensemble: the mixture of the members' bin distributions (its mean is the mean of theirs, its quantile
    # between theirs); members that read differently are refused
    paths["other"] = saved("other.ckpt", seed=1)
    second = NetworkObstacles(paths["other"]).distances(frames)
    both = NetworkObstacles([paths["traversability"], paths["other"]]).distances(frames)
    np.testing.assert_allclose(both, (mean + second) / 2, rtol=1e-5)
    assert not np.allclose(mean, second)
    q = [NetworkObstacles(p, quantile=0.3).distances(frames) for p in (paths["traversability"], paths["other"])]
    mixed = NetworkObstacles([paths["traversability"], paths["other"]], quantile=0.3).distances(frames)
    assert (mixed >= np.minimum(*q) - 1e-6).all() and (mixed <= np.maximum(*q) + 1e-6).all()
    with pytest.raises(ValueError, match="an ensemble needs them alike"):
        NetworkObstacles([paths["traversability"], saved("wide.ckpt", columns=4)])
    # python -m flona.evaluate +experiment=obstacle_depth ckpt_path=<sensor>: scored as a sensor, offline
    scores = evaluate(eval_cfg(tmp_path / "offline", micro_world, "+experiment=obstacle_depth", "logger=none",
                               f"ckpt_path={paths['traversability']}", "localization.frames_per_scene=4"))
    assert scores["frames"] == 4 * len(FloNaDataset(micro_world).scenes("test")) and "recall" in scores["scores"]
    assert (tmp_path / "offline" / "obstacle_sensor.md").is_file()


def test_a_policys_obstacle_head_as_the_sensor(micro_world, tmp_path):
    """evaluation.obstacles.sensor=policy: the obstacle head of the FloDiff checkpoint ckpt_path reads each
    column's distance from the current frame, for FloDiff and for the route follower; a checkpoint without the
    head, or no checkpoint, is refused."""
    from flona.data.transforms import prepare_image
    from flona.evaluation.route_memory import PolicyObstacles

    torch.manual_seed(0)
    cfg = compose("train", ["+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}",
                            "model.heads.obstacle_columns=6"])
    model = instantiate(cfg.model).eval()
    path = tmp_path / "head.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams),
                "pytorch-lightning_version": L.__version__}, path)
    frames = [SimpleNamespace(image=np.full((48, 48, 3), v, np.uint8)) for v in (40, 200)]
    sensor = PolicyObstacles(model, fov=45.0)
    got = sensor.distances(frames)
    size = model.image_size
    expected = model.obstacle_depths(torch.from_numpy(np.stack([prepare_image(f.image, size, square="crop")
                                                                for f in frames])))
    assert got.shape == (2, 6) and sensor.angles.shape == (6,)
    np.testing.assert_allclose(got, expected.numpy(), rtol=1e-6)
    args = ["evaluation.max_episodes=2", "evaluation.obstacles.sensor=policy", "logger=none", f"ckpt_path={path}"]
    for experiment in ("loc_gt", "route_gt"):
        metrics = evaluate(eval_cfg(tmp_path / experiment, micro_world, f"+experiment={experiment}", *args))
        assert metrics["episodes"] == 2
    plain = tmp_path / "plain.ckpt"
    torch.manual_seed(0)
    bare = random_policy("loc_gt", micro_world)
    torch.save({"state_dict": bare.state_dict(), "hyper_parameters": dict(bare.hparams),
                "pytorch-lightning_version": L.__version__}, plain)
    with pytest.raises(ValueError, match="evaluation.obstacles.sensor.*no obstacle head"):
        evaluate(eval_cfg(tmp_path / "bare", micro_world, "+experiment=route_gt", *args[:-1], f"ckpt_path={plain}"))
    # scored offline as a sensor by the route memory's rule, read as in rollouts
    offline = ["+experiment=obstacle_depth", "logger=none", "localization.frames_per_scene=3"]
    scores = evaluate(eval_cfg(tmp_path / "offline", micro_world, *offline, f"ckpt_path={path}"))
    assert scores["frames"] == 3 * len(FloNaDataset(micro_world).scenes("test"))
    assert scores["scores"]["columns"] == 6 * scores["frames"] and 0 < scores["depth_l1_m"] < 3.3
    with pytest.raises(ValueError, match="ckpt_path.*holds a FloDiff policy.*obstacle head"):
        evaluate(eval_cfg(tmp_path / "offline_bare", micro_world, *offline, f"ckpt_path={plain}"))
    with pytest.raises(ValueError, match="ckpt_path"):
        evaluate(eval_cfg(tmp_path / "none", micro_world, "+experiment=route_gt", *args[:-1]))


def test_a_policy_with_a_depth_sensor_rolls_out_from_its_checkpoint(micro_world, tmp_path):
    """model.depth_sensor: the checkpoint holds the frozen sensor's weights beside the policy's, the evaluation
    loads it and the agent feeds the sensor's depths of each current frame."""
    from test_policy import _depth_sensor

    torch.manual_seed(0)
    cfg = compose("train", ["+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}",
                            f"model.depth_sensor={_depth_sensor(tmp_path)}"])
    model = instantiate(cfg.model).eval()
    assert any(k.startswith("depth_sensor.") for k in model.state_dict())
    path = tmp_path / "depths.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams),
                "pytorch-lightning_version": L.__version__}, path)
    metrics = evaluate(eval_cfg(tmp_path / "run", micro_world, "+experiment=loc_gt", "evaluation.max_episodes=2",
                                "logger=none", f"ckpt_path={path}"))
    assert metrics["episodes"] == 2


def test_missing_checkpoint_is_named(micro_world, tmp_path):
    with pytest.raises(ValueError, match="ckpt_path"):
        evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_gt"))


@pytest.mark.slow
def test_rollout_callback_logs_during_training(micro_world, tmp_path):
    train(compose("train", [
        "+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}", f"run_dir={tmp_path}", "callbacks=rollout",
        "trainer.max_epochs=1", "callbacks.rollout.every_n_epochs=1", "callbacks.rollout.max_episodes=2",
        "callbacks.rollout.num_samples=1", "logger=[csv,tensorboard]"]))
    logged = (tmp_path / "csv" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert "rollout/sr/tau_d=0.3/tau_c=50" in logged and "rollout/episodes" in logged
    assert (tmp_path / "rollouts" / "epoch_000" / "metrics.json").is_file()
