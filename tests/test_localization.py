import lightning as L
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from flona.localization import (ColumnDepthNet, DepthBins, F3LocLocalizer, HistogramFilter, LocalizerDataModule,
                                LocalizerFrames, RayCaster, TableMatcher, build_table, column_angles,
                                floorplan_depths, load_or_build_table, pose_errors, recall, relative_motion,
                                sequential_success)
from flona.localization.checkpoint import load_localizer
from flona.localization.close_views import close_view_poses
from flona.localization.filter import TEMPERATURE_CANDIDATES, calibrated_temperature, moved_to_current
from flona.map_frame import MapFrame


def box_room(side_px=600, wall_px=100):
    """A square room centred on the origin: free inside [wall_px, side_px - wall_px) pixels, 1 cm / px."""
    fp = np.zeros((side_px, side_px), np.uint8)
    fp[wall_px:side_px - wall_px, wall_px:side_px - wall_px] = 255
    return fp, MapFrame(side_px, side_px)


def asymmetric_room():
    """An 7 x 6 m room with a notch, a pillar and a corner block (no symmetry)."""
    fp, frame = box_room(800, 0)
    fp[:] = 0
    fp[100:700, 50:750] = 255  # x in [-3.5, 3.5], y in [-3, 3]
    fp[100:350, 500:750] = 0
    fp[450:520, 200:260] = 0
    fp[600:700, 50:120] = 0
    return fp, frame


def test_ray_casting_matches_hand_computed_distances():
    fp = np.zeros((500, 700), np.uint8)
    fp[100:400, 100:600] = 255  # walls at x = -2.5 / 2.5 m and y = -1.5 / 1.5 m
    caster = RayCaster(fp, MapFrame(500, 700), max_range=10.0)
    origins = np.array([[0.0, 0.0], [1.0, 0.5], [-2.0, -1.0]])
    angles = np.radians([0, 90, 180, 270, 45])
    d = caster.cast(origins, angles)
    diag = lambda dx, dy: np.hypot(min(dx, dy), min(dx, dy))  # 45 deg: the nearer of the two walls
    expected = np.array([[2.5, 1.5, 2.5, 1.5, diag(2.5, 1.5)],
                         [1.5, 1.0, 3.5, 2.0, diag(1.5, 1.0)],
                         [4.5, 2.5, 0.5, 0.5, diag(4.5, 2.5)]])
    assert d.shape == (3, 5) and d.dtype == np.float32
    assert np.abs(d - expected).max() < 0.011
    assert caster.cast(np.array([[-3.0, 0.0]]), angles).max() == 0.0  # origin on a wall
    short = RayCaster(fp, MapFrame(500, 700), max_range=1.0)
    assert np.allclose(short.cast(origins[:1], angles), 1.0)  # truncated at the range
    open_map = RayCaster(np.full((100, 100), 255, np.uint8), MapFrame(100, 100), max_range=5.0)
    assert np.allclose(open_map.cast(np.zeros((1, 2)), angles), 5.0)  # leaving the map: max range
    with pytest.raises(ValueError, match="finite"):
        caster.cast(np.array([[np.nan, 0.0]]), angles)


def test_table_is_symmetric_under_quarter_turns_in_a_square_room():
    fp, frame = box_room()
    table = build_table(fp, frame, cell=0.1, n_orientations=36, max_range=10.0)
    r, c = table.nearest_cell(np.zeros(2))
    assert np.allclose(table.cell_xy(r, c), 0.0)
    fan = table.depths[r, c]
    assert np.abs(np.roll(fan, 9) - fan).max() < 0.02  # a 90-degree turn = 9 index shifts
    assert abs(fan[0] - 2.0) < 0.011 and abs(fan[4] - 2.0 / np.cos(np.radians(40))) < 0.02
    assert not table.valid[0, 0] and np.isnan(table.depths[0, 0]).all()  # cells on walls are skipped
    assert np.nanmax(table.depths) <= 10.0


def test_table_cache_round_trip(tmp_path, monkeypatch):
    fp, frame = box_room(300, 50)
    first = load_or_build_table(fp, frame, tmp_path, "Room_0")
    files = list(tmp_path.glob("Room_0_raytable_*.npy"))
    assert len(files) == 1
    import flona.localization.table as table_module
    monkeypatch.setattr(table_module, "build_table", lambda *a, **k: pytest.fail("cached table rebuilt"))
    again = load_or_build_table(fp, frame, tmp_path, "Room_0")
    assert np.array_equal(first.depths, again.depths, equal_nan=True) and again.x0 == first.x0
    monkeypatch.undo()
    fp[100:120, 100:120] = 0  # a changed floor plan gets a new file
    load_or_build_table(fp, frame, tmp_path, "Room_0")
    assert len(list(tmp_path.glob("Room_0_raytable_*.npy"))) == 2


def test_depth_bins_and_column_angles():
    bins = DepthBins()
    c = bins.centres
    assert len(c) == 128 and np.isclose(c[0], 0.1) and np.isclose(c[-1], 15.0) and (np.diff(c) > 0).all()
    assert np.allclose(np.diff(c.astype(np.float64) ** -0.2), (15.0 ** -0.2 - 0.1 ** -0.2) / 127, atol=1e-5)
    logits = torch.full((2, 3, 128), -1e4)
    logits[..., 17] = 0.0
    assert torch.allclose(bins.expectation(logits), torch.tensor(float(c[17])))
    depths = torch.tensor([[0.05, 0.1, 0.37, 2.5, 14.9, 20.0]])
    soft = bins.soft_labels(depths)
    assert soft.shape == (1, 6, 128) and torch.allclose(soft.sum(-1), torch.ones(1, 6))
    assert ((soft > 0).sum(-1) <= 2).all() and soft[0, 0, 0] == 1 and soft[0, -1, -1] == 1
    u = torch.as_tensor(c) ** -0.2  # the split is linear in d^-0.2, so the weights' mean of u is the depth's u
    assert torch.allclose(soft @ u, depths.clamp(0.1, 15.0) ** -0.2, atol=1e-5)
    assert torch.allclose(bins.quantile(logits, 0.3), torch.tensor(float(c[17])))  # all mass in one bin
    two = torch.full((1, 128), -1e4)
    two[0, [10, 60]] = 0.0  # half the mass near, half far: low quantiles read the near bin, high ones the far
    assert bins.quantile(two, 0.25).item() == pytest.approx(float(c[10]), abs=1e-4)
    assert bins.quantile(two, 0.75).item() == pytest.approx(float(c[60]), abs=1e-4)
    with pytest.raises(ValueError, match="quantile"):
        bins.quantile(two, 1.0)
    a = column_angles(40, 90.0)
    assert a[0] > 0 > a[-1] and np.allclose(a, -a[::-1]) and np.degrees(a[0]) < 45.0
    assert np.isclose(np.tan(a[0]), (20 - 0.5) / 20)  # f = (N/2) / tan(hfov/2)


def test_depth_labels_sign_convention_against_a_render():
    """A red pillar left of the heading shows on the image's left, where the labels are short."""
    from flona.scenes import Box, Part, Scene, floor_plan, map_frame_for
    from flona.scenes.layout import Layout, Rect, Room
    from flona.sim.camera import CameraConfig
    from flona.sim.world import SimWorld

    grey, red = (0.6, 0.6, 0.6, 1.0), (0.9, 0.05, 0.05, 1.0)
    walls = [Box((0.0, 2.05, 1.3), (4.2, 0.1, 2.6)), Box((0.0, -2.05, 1.3), (4.2, 0.1, 2.6)),
             Box((2.05, 0.0, 1.3), (0.1, 4.2, 2.6)), Box((-2.05, 0.0, 1.3), (0.1, 4.2, 2.6))]
    parts = [Part("floor", "floor", grey, [Box((0.0, 0.0, -0.05), (4.2, 4.2, 0.1))]),
             Part("walls", "wall", grey, walls),
             Part("pillar", "wall", red, [Box((1.2, 0.8, 1.3), (0.3, 0.3, 2.6))])]
    scene = Scene("Box_0", "small", 0, Layout(Rect(-2.1, -2.1, 2.1, 2.1), [Room(0, Rect(-2, -2, 2, 2))]), parts)
    frame = map_frame_for(scene)
    caster = RayCaster(floor_plan(scene, frame), frame, max_range=20.0)
    camera = CameraConfig(fov=90.0, resolution=32)
    with SimWorld(camera) as world:
        world.load_scene(scene)
        image = world.render(0.0, 0.0, 0.0).astype(int)
    row = image[camera.resolution // 2]
    red_cols = np.flatnonzero((row[:, 0] > 60) & (row[:, 0] > 2 * row[:, 1]) & (row[:, 0] > 2 * row[:, 2]))
    depth = floorplan_depths(caster, np.zeros((1, 3)), camera.resolution, camera.fov)[0]
    short_cols = np.flatnonzero(depth < 1.5)  # the pillar's face is ~1.05 m ahead, the far wall 1.95 m
    assert len(red_cols) >= 3 and red_cols.max() < camera.resolution // 2
    overlap = len(np.intersect1d(red_cols, short_cols)) / len(np.union1d(red_cols, short_cols))
    assert overlap > 0.7, (red_cols, short_cols)


def test_single_frame_localization_with_perfect_depths():
    fp, frame = asymmetric_room()
    table = build_table(fp, frame)
    caster = RayCaster(fp, frame, max_range=20.0)
    for fov in (45.0, 90.0):
        matcher = TableMatcher(table, fov, num_columns=40)
        assert len(matcher.offsets) == (5 if fov == 45 else 9)  # as many 10-degree rays as the fov covers
        for pose in ([-2.5, -1.0, np.radians(30)], [1.0, 2.0, np.radians(-120)]):  # on the table's grid
            depths = floorplan_depths(caster, np.array([pose]), 40, fov)[0]
            est = matcher.localize(depths)
            dist, dyaw = pose_errors(est[None], np.array([pose]))
            assert dist[0] < 0.15 and dyaw[0] < 11  # flat walls: a neighbouring cell may tie
            r, c = table.nearest_cell(np.array(pose[:2]))
            o = round(pose[2] / table.orientation_step) % 36
            table_rays = table.depths[r, c, [(o + k) % 36 for k in matcher.offsets]]
            # rays interpolated from the columns match the table's (except across a depth edge)
            assert np.median(np.abs(matcher.rays_from_depths(depths) - table_rays)) < 0.02
    with pytest.raises(ValueError, match="field of view"):
        TableMatcher(table, 45.0, num_rays=11)


def test_bin_likelihood_matching_localizes_and_weighs_sure_columns_more():
    fp, frame = asymmetric_room()
    table = build_table(fp, frame, n_orientations=72)
    caster = RayCaster(fp, frame, max_range=20.0)
    bins = DepthBins(128, 0.1, 15.0, -0.2)
    matcher = TableMatcher(table, 45.0, num_columns=40, ray_spacing=5.0, bin_edges=bins.edges)  # 9 rays
    pose = np.array([-2.5, -1.0, np.radians(30)])  # a view no other pose repeats within the bins' width
    depths = floorplan_depths(caster, pose[None], 40, 45.0)[0]
    sharp = bins.soft_labels(torch.from_numpy(depths).double()).numpy()  # (40, 128): the exact depths as bins
    dist, dyaw = pose_errors(matcher.localize(sharp)[None], pose[None])
    assert dist[0] < 0.15 and dyaw[0] < 11
    cost = matcher.cost(sharp)
    assert cost.shape == table.shape and np.isinf(cost[~table.valid]).all()
    r, c = table.nearest_cell(pose[:2])
    o = round(pose[2] / table.orientation_step) % 72
    # by hand at the true pose: each ray's mixture of its columns, floored, per bin
    rays = (1 - matcher.floor) * (matcher._interp @ sharp) + matcher.floor / 128
    scales = np.cos(matcher.ray_angles)
    table_rays = table.depths[r, c, [(o + k) % 72 for k in matcher.offsets]]
    which = np.searchsorted(bins.edges[1:-1], table_rays * scales)
    by_hand = -np.log(rays[np.arange(len(rays)), which]).sum()
    assert np.isclose(cost[r, c, o], by_hand, rtol=1e-4)
    # a column made unsure (uniform) costs less where it is wrong than a sharp wrong one
    wrong = sharp.copy()
    wrong[15:25] = bins.soft_labels(torch.full((10,), 0.5, dtype=torch.float64)).numpy()
    unsure = sharp.copy()
    unsure[15:25] = 1.0 / 128
    assert matcher.cost(unsure)[r, c, o] < matcher.cost(wrong)[r, c, o]
    # the fused cost of one frame is its own cost; the filter takes bin observations too
    assert np.allclose(matcher.fused_cost(sharp[None], np.zeros((1, 3))), cost)
    filt = HistogramFilter(matcher)
    assert filt.step(sharp).shape == (3,)
    with pytest.raises(ValueError, match="bin probabilities"):
        matcher.cost(sharp[:, :64])
    with pytest.raises(ValueError, match="bin_edges"):
        TableMatcher(table, 45.0).cost(sharp)


def test_binned_windows_mark_rays_at_the_max_range():
    fp, frame = box_room()
    table = build_table(fp, frame, max_range=1.5)  # the room's walls lie 0.1 .. 2.8 m away: many rays truncated
    edges = np.array([0.1, 0.5, 1.0, 2.0])
    index = table.binned_windows((0, 1), np.ones(2), edges)
    _, windows = table.windows((0, 1))
    assert index.dtype == np.int16 and index.shape == windows.shape
    assert ((index == 3) == (windows >= 1.5 * (1 - 1e-6))).all()
    near = windows < 0.5
    assert (index[near] == 0).all() and (index[(windows >= 1.0) & (windows < 1.5)] == 2).all()
    assert table.binned_windows((0, 1), np.ones(2), edges) is index  # cached


def test_histogram_filter_converges_with_perfect_depths():
    fp, frame = asymmetric_room()
    table = build_table(fp, frame)
    caster = RayCaster(fp, frame, max_range=20.0)
    filt = HistogramFilter(TableMatcher(table, 90.0, num_columns=40), sigma_xy=0.1, sigma_theta=0.1)
    x, odometry, errors = np.array([-2.03, 0.02, 0.05]), (0.1, 0.01, 0.04), []
    for step in range(25):
        if step:
            c, s = np.cos(x[2]), np.sin(x[2])
            previous, x = x, x + [c * odometry[0] - s * odometry[1], s * odometry[0] + c * odometry[1], odometry[2]]
            assert np.allclose(relative_motion(previous, x), odometry)
        depths = floorplan_depths(caster, x[None], 40, 90.0)[0]
        est = filt.step(depths, odometry if step else None)
        errors.append(pose_errors(est[None], x[None]))
    assert errors[-1][0][0] < 0.2 and errors[-1][1][0] < 10
    belief = np.exp(filt.log_belief)
    assert np.isclose(belief.sum(), 1.0) and np.isneginf(filt.log_belief[~table.valid]).all()


def test_moved_to_current_reads_each_volume_at_the_pose_the_frame_was_taken_from():
    fp, frame = asymmetric_room()
    table = build_table(fp, frame)
    volume = np.arange(np.prod(table.shape), dtype=np.float32).reshape(table.shape)
    relative = (-0.62, 0.31, 2 * table.orientation_step)  # 0.62 m behind, 0.31 m left, turned 20 degrees
    moved = moved_to_current(table, volume, relative)
    for r, c, o in ((30, 35, 0), (20, 50, 9), (40, 22, 31)):
        theta = o * table.orientation_step
        here = table.cell_xy(r, c)
        there = here + [np.cos(theta) * relative[0] - np.sin(theta) * relative[1],
                        np.sin(theta) * relative[0] + np.cos(theta) * relative[1]]
        rr, cc = table.nearest_cell(there)
        assert moved[r, c, o] == volume[rr, cc, (o + 2) % 36]
    assert np.isinf(moved_to_current(table, volume, (100.0, 0.0, 0.0))).all()  # every source off the grid


def test_fused_frames_are_matched_at_the_current_pose():
    fp, frame = asymmetric_room()
    table = build_table(fp, frame)
    caster = RayCaster(fp, frame, max_range=20.0)
    matcher = TableMatcher(table, 45.0, num_columns=40)
    current = np.array([1.0, 2.0, np.radians(-120)])
    poses = [current]
    for back in (0.5, 1.0):  # frames taken earlier on the way, behind the robot, on the table's grid
        poses.append(np.array([*table.cell_xy(*table.nearest_cell(current[:2] - back * np.array(
            [np.cos(current[2]), np.sin(current[2])]))), current[2] + np.radians(10)]))
    depths = floorplan_depths(caster, np.stack(poses), 40, 45.0)
    relative = np.stack([relative_motion(current, p) for p in poses])
    fused = matcher.fused_cost(depths, relative)
    r, c = table.nearest_cell(current[:2])
    o = round(current[2] / table.orientation_step) % 36
    # the fused L1 at the true pose is each frame's L1 at its own true pose
    own = [matcher.ray_l1(d)[(*table.nearest_cell(p[:2]), round(p[2] / table.orientation_step) % 36)]
           for d, p in zip(depths, poses)]
    assert np.isclose(fused[r, c, o], sum(own), atol=1e-4)
    dist, dyaw = pose_errors(matcher.localize_fused(depths, relative)[None], current[None])
    assert dist[0] < 0.15 and dyaw[0] < 6
    with pytest.raises(ValueError, match="relative poses"):
        matcher.fused_cost(depths, relative[:2])


def _exact_depth_calibration(table, caster, fov, rng, noise=0.0, n=48):
    """The calibrated temperature of ``n`` random poses on free cells, their exact depths plus ``noise``."""
    rows, cols = np.nonzero(table.valid)
    pick = rng.choice(len(rows), n, replace=False)
    poses = np.column_stack([table.cell_xy(rows[pick], cols[pick]) + rng.uniform(-0.05, 0.05, (n, 2)),
                             rng.uniform(-np.pi, np.pi, n)])
    depths = floorplan_depths(caster, poses, 40, fov) + rng.normal(0.0, noise, (n, 40)) if noise else \
        floorplan_depths(caster, poses, 40, fov)
    matcher = TableMatcher(table, fov, 40)
    return calibrated_temperature(np.stack([matcher.nll_per_temperature(d, p) for d, p in zip(depths, poses)]))


def test_calibrated_temperature_follows_the_depth_error():
    fp, frame = asymmetric_room()
    table, caster = build_table(fp, frame), RayCaster(fp, frame, max_range=20.0)
    exact = _exact_depth_calibration(table, caster, 45.0, np.random.default_rng(0))
    noisy = _exact_depth_calibration(table, caster, 45.0, np.random.default_rng(0), noise=1.0)
    assert exact < 1.0 < noisy < 40.0  # exact depths: sharp; F3Loc's fixed 40 m is flatter than either
    assert exact in TEMPERATURE_CANDIDATES and noisy in TEMPERATURE_CANDIDATES
    with pytest.raises(ValueError, match="nll must be"):
        calibrated_temperature(np.zeros((3, 2)))


def test_filter_with_one_frame_steps_stays_locked():
    """0.045 m steps (one frame of the data) with exact depths at a 45 degree view: with the calibrated
    temperature the filter locks on and stays within 0.3 m."""
    fp, frame = asymmetric_room()
    table, caster = build_table(fp, frame), RayCaster(fp, frame, max_range=20.0)
    lam = _exact_depth_calibration(table, caster, 45.0, np.random.default_rng(0))
    t = np.arange(120) * 0.045
    x, y = -3.0 + 0.7 * t, -1.2 + 0.4 * np.sin(t)
    path = np.column_stack([x, y, np.arctan2(np.gradient(y), np.gradient(x))])
    assert all(table.valid[table.nearest_cell(p[:2])] for p in path)
    filt = HistogramFilter(TableMatcher(table, 45.0, 40, temperature=lam))
    errors = []
    for i, pose in enumerate(path):
        est = filt.step(floorplan_depths(caster, pose[None], 40, 45.0)[0],
                        relative_motion(path[i - 1], pose) if i else None)
        errors.append(pose_errors(est[None], pose[None])[0][0])
    assert max(errors[40:]) < 0.3, np.round(errors, 2)


def test_filter_motion_moves_mass_along_the_heading():
    fp, frame = box_room()
    table = build_table(fp, frame)
    filt = HistogramFilter(TableMatcher(table, 90.0))
    r, c = table.nearest_cell(np.array([-1.0, -1.0]))
    for orientation, expected in ((0, [-0.5, -1.0]), (9, [-1.0, -0.5])):  # yaw 0 moves +x, 90 deg moves +y
        filt.log_belief = np.full(table.shape, -np.inf)
        filt.log_belief[r, c, orientation] = 0.0
        filt.predict((0.5, 0.0, 0.0))
        assert np.allclose(filt.estimate()[:2], expected)
    filt.predict((0.0, 0.0, np.radians(30)))
    assert np.isclose(filt.estimate()[2], np.radians(120))


def test_recall_and_sequential_success():
    gt = np.zeros((4, 3))
    pred = np.array([[0.05, 0, 0], [0.3, 0, 0], [0.0, 0.8, np.radians(45)], [2.0, 0, 0]])
    r = recall(pred, gt)
    assert r == {"recall_0.1m": 25.0, "recall_0.5m": 50.0, "recall_1m": 75.0, "recall_1m_30deg": 50.0}
    dist, dyaw = pose_errors(np.array([[0, 0, np.radians(170)]]), np.array([[3, 4, np.radians(-170)]]))
    assert np.isclose(dist[0], 5.0) and np.isclose(dyaw[0], 20.0)
    s = sequential_success(np.array([[3.0, 0.5, 0.2], [3.0, 2.0, 0.9]]), threshold=1.0)
    assert np.allclose(s, [0.0, 50.0, 100.0])


def tiny_model(**kw):
    return F3LocLocalizer(backbone="test_resnet", num_columns=8, num_bins=16, embed_dim=32, num_heads=4,
                          fov=90.0, **kw)


def test_network_output_shapes():
    torch.manual_seed(0)
    images = torch.randn(2, 3, 64, 64)
    net = ColumnDepthNet("test_resnet", num_columns=40, num_bins=128, embed_dim=32, num_heads=4)
    assert net(images).shape == (2, 40, 128)
    tokens = ColumnDepthNet("test_resnet", features_only=False, num_columns=12, num_bins=128, embed_dim=32,
                            num_heads=4)
    assert tokens(images).shape == (2, 12, 128)
    with pytest.raises(ValueError, match="images"):
        net(torch.randn(2, 64, 64))


def synthetic_batches(n=2, batch=3, size=32, columns=8):
    g = torch.Generator().manual_seed(0)
    return [{"image": torch.randn(batch, 3, size, size, generator=g),
             "depth": torch.rand(batch, columns, generator=g) * 3 + 0.5} for _ in range(n)]


def test_training_step_runs_and_localize_restores_the_mode():
    torch.manual_seed(0)
    model = tiny_model()
    trainer = L.Trainer(max_steps=2, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0)
    batches = synthetic_batches(n=2)
    trainer.fit(model, DataLoader(batches, batch_size=None))
    assert np.isfinite(float(trainer.callback_metrics["train/loss"]))
    logits = model(batches[0]["image"])
    plain = model.depth_loss(logits, batches[0]["depth"])
    model.hparams.bin_weight = 0.5  # the likelihood term adds to the loss
    both = model.depth_loss(logits, batches[0]["depth"])
    assert "bin_nll" not in plain and torch.allclose(both["loss"], plain["loss"] + 0.5 * both["bin_nll"])
    model.hparams.bin_weight = 0.0
    # obstacle sensors: the columns nearer than the floor plan weigh more in the L1, and are logged apart
    target = batches[0]["depth"]
    plan = target + torch.tensor([0.0, 1.0] * 4)  # every second column sees something the plan does not show
    model.hparams.obstacle_weight = 3.0
    weighted = model.depth_loss(logits, target, plan)
    error = (model.bins.expectation(logits) - target).abs()
    w = 1 + 3.0 * (target < plan - 0.1).float()
    torch.testing.assert_close(weighted["loss"] - plain["loss"], (w * error).sum() / w.sum() - error.mean())
    torch.testing.assert_close(weighted["obstacle_l1"], error[:, 1::2].mean())
    torch.testing.assert_close(weighted["depth_l1"], plain["depth_l1"])
    with pytest.raises(ValueError, match="model.obstacle_weight"):
        model.depth_loss(logits, target)  # no floor-plan depths: a localizer's data
    model.hparams.obstacle_weight = 0.0
    table = build_table(*box_room(300, 50))
    model.train()
    images = batches[0]["image"]
    poses = model.localize(images, table)
    assert model.net.training and poses.shape == (len(images), 3)
    assert model.localize(images[:1], [table]).shape == (1, 3)
    # eval mode: the depths (hence the likelihoods) of a frame do not depend on the batch it comes in;
    # poses are not compared, since argmax ties in a symmetric room may break either way
    batched, single = model.predict_depths_eval(images), model.predict_depths_eval(images[:1])
    assert model.net.training and torch.allclose(single[0], batched[0], atol=1e-5)


def test_bin_matching_model_hands_the_matcher_its_distributions():
    torch.manual_seed(0)
    model = tiny_model(matching="bins", ray_spacing=5.0).eval()
    images = torch.randn(3, 3, 32, 32)
    seen = model.observations_eval(images)
    assert seen.shape == (3, 8, 16) and np.allclose(seen.sum(-1), 1.0, atol=1e-5)
    table = build_table(*box_room(300, 50), n_orientations=72)
    matcher = model.matcher(table)
    assert np.allclose(matcher.cost(seen[0]), matcher.bin_nll(seen[0]))
    assert model.localize(images, table).shape == (3, 3)
    depths = tiny_model(ray_spacing=5.0).eval().observations_eval(images)
    assert depths.shape == (3, 8)  # matching=l1: the expected depths
    with pytest.raises(ValueError, match="model.matching"):
        tiny_model(matching="laplace")


def test_cosine_learning_rate_decays_over_the_run_and_unknown_schedules_are_refused():
    trainer = L.Trainer(max_epochs=2, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0)
    model = tiny_model(lr=1e-3, lr_schedule="cosine", min_lr_ratio=0.1)
    trainer.fit(model, DataLoader(synthetic_batches(n=2), batch_size=None))
    factor = trainer.lr_scheduler_configs[0].scheduler.lr_lambdas[0]
    assert [round(factor(s), 6) for s in (0, 2, 4)] == [1.0, 0.55, 0.1]  # 4 steps, no warm-up
    assert trainer.optimizers[0].param_groups[0]["lr"] == pytest.approx(1e-4)
    with pytest.raises(ValueError, match="model.lr_schedule"):
        tiny_model(lr_schedule="step")


def test_obstacle_depths_see_the_furniture_the_floor_plan_leaves_out(micro_world):
    plan = LocalizerFrames(micro_world, "val", image_size=32, columns=8, seed=0)
    trav = LocalizerFrames(micro_world, "val", image_size=32, columns=8, seed=0, depth_map="traversability")
    a = np.stack([plan[i]["depth"].numpy() for i in range(len(plan))])
    b = np.stack([trav[i]["depth"].numpy() for i in range(len(trav))])
    assert (b <= a + 0.02).all()  # furniture only ever comes before the walls
    assert (b < a - 0.3).mean() > 0.01  # and some columns look at it (2 % of them in this scene)
    assert "plan_depth" not in plan[0]  # the obstacle sensor's frames carry the plan's depths beside theirs
    np.testing.assert_array_equal(np.stack([trav[i]["plan_depth"].numpy() for i in range(len(trav))]), a)
    torch.manual_seed(0)
    mirrored = LocalizerFrames(micro_world, "val", image_size=32, columns=8, seed=0, depth_map="traversability",
                               augment=True)
    for i in range(len(mirrored)):  # mirrored together: each column's pair of depths still belongs together
        s = mirrored[i]
        assert {tuple(r) for r in np.stack([s["depth"], s["plan_depth"]], 1).round(4)} <= \
            {tuple(r) for r in np.stack([b[i], a[i]], 1).round(4)}
    with pytest.raises(ValueError, match="data.depth_map"):
        LocalizerFrames(micro_world, "train", depth_map="walls")


def test_close_view_poses_face_a_near_obstacle_inside_the_building():
    fp, frame = box_room(600, 100)  # a 4 x 4 m room
    trav = fp.copy()
    trav[280:320, 280:320] = 0  # a 0.4 m box in its middle, not on the plan
    rng = np.random.default_rng(0)
    poses = close_view_poses(trav, fp, frame, 400, (0.18, 1.0), fov=90.0, rng=rng)
    assert poses.shape == (400, 3)
    caster = RayCaster(trav, frame, 20.0)
    ranges = floorplan_depths(caster, poses, 91, 90.0, 0.0, 15.0) / np.cos(column_angles(91, 90.0))  # (400, 91)
    x, y = np.abs(poses[:, 0]), np.abs(poses[:, 1])
    to_box = np.hypot(np.maximum(x - 0.2, 0), np.maximum(y - 0.2, 0))
    nearest = np.minimum(to_box, 2.0 - np.maximum(x, y))  # metres to the box or the room's walls
    assert (nearest > 0.16).all() and (nearest < 1.02).all()  # all within the range, none on an obstacle
    assert 0.3 < (nearest < 0.59).mean() < 0.7  # drawn evenly over distance, not over area
    assert (ranges.min(1) < nearest + 0.03).all()  # turned by at most half the fov: the nearest point is in view
    with pytest.raises(ValueError, match="data.close_view_distance"):
        close_view_poses(trav, fp, frame, 4, (1.0, 0.5), fov=90.0, rng=rng)
    assert close_view_poses(trav, fp, frame, 4, (3.0, 4.0), fov=90.0, rng=rng).shape == (0, 3)


def test_close_views_join_the_training_frames_with_near_labels(micro_world):
    plain = LocalizerFrames(micro_world, "val", image_size=32, columns=8, seed=0, depth_map="traversability")
    close = LocalizerFrames(micro_world, "val", image_size=32, columns=8, seed=0, depth_map="traversability",
                            close_views=12)
    scenes = len(close.reader.scenes("val"))
    assert len(close) == len(plain) + 12 * scenes and close.close_images.shape[0] == 12 * scenes
    views = [i for i, (_, k, _) in enumerate(close.index) if k < 0]
    near = np.stack([close[i]["depth"].numpy() for i in views]).min(1)
    assert (near < 1.45).all()  # within the far end along a column up to 45 deg off the obstacle
    assert np.median(near) < np.median(np.stack([plain[i]["depth"].numpy() for i in range(len(plain))]).min(1))
    again = LocalizerFrames(micro_world, "val", image_size=32, columns=8, seed=0, depth_map="traversability",
                            close_views=12)
    assert np.array_equal(again.close_images, close.close_images)  # seeded poses, deterministic renders


def test_dataset_yields_documented_shapes(micro_world):
    frames = LocalizerFrames(micro_world, "train", image_size=32, columns=8, max_frames=20, seed=0)
    sample = frames[0]
    assert sample["image"].shape == (3, 32, 32) and sample["image"].dtype == torch.float32
    assert sample["depth"].shape == (8,) and (sample["depth"] >= 0.1).all() and (sample["depth"] <= 15).all()
    assert sample["pose"].shape == (3,) and isinstance(sample["scene"], str)
    assert float(sample["fov"]) == frames.reader.scene_meta(sample["scene"])["camera"]["fov"]
    assert len(frames) == 20
    again = LocalizerFrames(micro_world, "train", image_size=32, columns=8, max_frames=20, seed=0)
    assert again.index == frames.index  # seeded subset
    dm = LocalizerDataModule(micro_world, image_size=32, batch_size=4, num_workers=0, columns=8,
                             max_val_frames=8)
    batch = next(iter(dm.train_dataloader()))
    assert batch["image"].shape == (4, 3, 32, 32) and batch["depth"].shape == (4, 8)
    assert batch["pose"].shape == (4, 3) and len(batch["scene"]) == 4


def test_augmented_frames_mirror_image_and_depths_together(micro_world):
    plain = LocalizerFrames(micro_world, "train", image_size=32, columns=8, max_frames=8, seed=0)
    augmented = LocalizerFrames(micro_world, "train", image_size=32, columns=8, max_frames=8, seed=0, augment=True)
    torch.manual_seed(0)
    mirrored = 0
    for i in range(8):
        a, b = plain[i], augmented[i]
        flipped = torch.equal(b["depth"], a["depth"].flip(0)) and not torch.equal(b["depth"], a["depth"])
        assert flipped or torch.equal(b["depth"], a["depth"])
        mirrored += flipped
        # colour gains only: the mirrored image's brightness pattern follows the mirrored depths
        image = (b["image"].flip(-1) if flipped else b["image"]).mean(0).ravel()
        if image.std() > 0.05 and a["image"].std() > 0.05:
            assert np.corrcoef(image, a["image"].mean(0).ravel())[0, 1] > 0.8
    assert 0 < mirrored < 8


def test_frames_per_epoch_draws_new_frames_each_epoch(micro_world):
    dm = LocalizerDataModule(micro_world, image_size=32, batch_size=4, num_workers=0, columns=8,
                             max_val_frames=8, frames_per_epoch=8)
    first = [tuple(p.tolist()) for b in dm.train_dataloader() for p in b["pose"]]
    dm.trainer = type("T", (), {"current_epoch": 1})()
    second = [tuple(p.tolist()) for b in dm.train_dataloader() for p in b["pose"]]
    assert len(first) == len(second) == 8 and len(set(first)) == 8 and set(first) != set(second)
    with pytest.raises(ValueError, match="data.frames_per_epoch"):
        LocalizerDataModule(micro_world, frames_per_epoch=0)


@pytest.mark.slow
def test_fit_logs_depth_and_recall_on_the_micro_world(micro_world, tmp_path):
    torch.manual_seed(0)
    dm = LocalizerDataModule(str(micro_world), image_size=32, batch_size=4, num_workers=0, columns=8,
                             max_train_frames=16, max_val_frames=8, table_cache_dir=str(tmp_path))
    model = F3LocLocalizer(backbone="test_resnet", num_columns=8, num_bins=16, embed_dim=32, num_heads=4,
                           calibrate_temperature=True)
    trainer = L.Trainer(max_epochs=1, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(model, datamodule=dm)
    metrics = trainer.callback_metrics
    assert {"val/depth_l1", "val/recall_0.1m", "val/recall_1m_30deg"} <= set(metrics)
    assert list(tmp_path.glob("*_raytable_*.npy"))
    # the calibrated temperature replaces F3Loc's 40 m and travels in the checkpoint
    assert float(metrics["val/temperature"]) == pytest.approx(model.hparams.temperature) and model.hparams.temperature != 40.0
    trainer.save_checkpoint(tmp_path / "loc.ckpt")
    assert load_localizer(tmp_path / "loc.ckpt").model.hparams.temperature == model.hparams.temperature


def test_interior_only_tables_skip_cells_outside_the_outer_walls():
    fp = np.full((400, 400), 255, np.uint8)
    fp[100:300, 100:300] = 0
    fp[110:290, 110:290] = 255  # a walled 1.8 m room inside free space
    frame = MapFrame(400, 400)
    everywhere, inside = build_table(fp, frame), build_table(fp, frame, interior_only=True)
    rows, cols = np.nonzero(inside.valid)
    assert np.abs(inside.cell_xy(rows, cols)).max() <= 0.9 and len(rows) >= 17 * 17
    assert everywhere.valid.sum() == len(rows) + (40 * 40 - 20 * 20)  # plus the free cells outside
    fp[190:210, 100:110] = 255  # an opening to the outside: no inside any more, every free cell is kept
    assert build_table(fp, frame, interior_only=True).valid.sum() == build_table(fp, frame).valid.sum()


def test_the_localization_layer_does_not_import_the_evaluation_layer():
    import subprocess
    import sys

    code = ("import importlib, pkgutil, sys, flona.localization as L; "
            "[importlib.import_module(m.name) for m in pkgutil.walk_packages(L.__path__, 'flona.localization.')]; "
            "sys.exit(any(m.startswith('flona.evaluation') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
