"""The policy's input builder: the route cue, the robot-frame goal, and training and rollout inputs built
by the same code."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from flona.config import to_dataclass
from flona.data.datamodule import FloNaDataModule
from flona.data.episodes import trajectory_yaws
from flona.data.inputs import InputConfig, PolicyInputs, goal_vector
from flona.data.reader import FloNaDataset
from flona.data.segments import SegmentConfig, SegmentSampler
from flona.evaluation.agents import FloDiffAgent
from flona.evaluation.rollout import Observation
from flona.map_frame import MapFrame
from flona.planning.route import RouteGrid, route_ahead
from test_policy import _depth_sensor, tiny_policy

RELATIVE = InputConfig(condition="relative", route_points=8, route_spacing=0.25, route_clearance=0.1)


@pytest.fixture(scope="module")
def two_rooms():
    """A 6 m x 4 m floor plan (1 cm/px): outer walls and a wall at x = 0 with a 0.9 m door at y in [1, 1.9]."""
    frame = MapFrame(400, 600, 0.01)
    plan = np.full((400, 600), 255, np.uint8)
    plan[:10], plan[-10:], plan[:, :10], plan[:, -10:] = 0, 0, 0, 0
    plan[:, 295:305] = 0
    rows = frame.world_to_index(np.array([[0.0, 1.0], [0.0, 1.9]]))[0]
    plan[rows[0]:rows[1], 295:305] = 255
    return plan, frame


def _door_crossing(route: np.ndarray) -> float:
    """y where the route crosses the wall line x = 0."""
    i = np.flatnonzero(np.diff(np.sign(route[:, 0])) != 0)[0]
    a, b = route[i], route[i + 1]
    return float(a[1] + (b[1] - a[1]) * (0 - a[0]) / (b[0] - a[0]))


def test_route_goes_through_the_door_and_keeps_clear_of_its_jambs(two_rooms):
    plan, frame = two_rooms
    start, goal = np.array([-2.0, -1.0]), np.array([2.0, -1.0])
    roomy = RouteGrid(plan, frame, radius=0.18, clearance=0.1).route(start, goal)
    tight = RouteGrid(plan, frame, radius=0.18, clearance=0.0).route(start, goal)
    assert np.allclose(roomy[0], start) and np.allclose(roomy[-1], goal)
    # the door spans y in [1.0, 1.9]: without clearance the route grazes the near jamb (radius only),
    # with it it keeps about radius + clearance from it
    assert _door_crossing(tight) - 1.0 < 0.18 + 0.04
    assert _door_crossing(roomy) - 1.0 >= 0.18 + 0.09 and 1.9 - _door_crossing(roomy) >= 0.18 + 0.09


def test_route_cue_is_robot_frame_points_held_at_the_goal(two_rooms):
    plan, frame = two_rooms
    builder = PolicyInputs(RELATIVE, image_size=32)
    position, goal = np.array([-2.0, -1.0]), np.array([-2.0, 0.5])  # 1.5 m straight "north" (+y)
    route = builder.route("A_0", plan, frame, position, math.pi / 2, goal)  # facing the goal
    assert route.shape == (8, 2) and route.dtype == np.float32
    metres = route * (8 * 0.25)
    np.testing.assert_allclose(metres[:6, 0], 0.25 * np.arange(1, 7), atol=0.03)  # ahead, every 0.25 m
    np.testing.assert_allclose(metres[:, 1], 0.0, atol=0.03)
    np.testing.assert_allclose(metres[6:], [[1.5, 0.0], [1.5, 0.0]], atol=0.03)  # held at the goal
    # turned 90 degrees to the right of the goal, the same route lies to the robot's left (+y)
    turned = builder.route("A_0", plan, frame, position, 0.0, goal) * 2.0
    np.testing.assert_allclose(turned[:6, 1], 0.25 * np.arange(1, 7), atol=0.03)
    # through the door: the first points head for the door (north-east), not straight at the wall
    east = builder.route("A_0", plan, frame, position, 0.0, np.array([2.0, -1.0])) * 2.0
    assert east[3, 1] > 0.3


def test_plan_rays_are_the_walls_round_the_robot_in_its_frame(two_rooms):
    """model.inputs.plan_rays: metres to the floor plan's walls along rays evenly round the robot, the first
    ahead, counter-clockwise, over plan_ray_range; the same whatever the yaw once turned with the robot."""
    plan, frame = two_rooms
    builder = PolicyInputs(dataclasses.replace(RELATIVE, plan_rays=4, plan_ray_range=2.0), image_size=32)
    # 0.45 m west of the wall at x = 0 (its face at -0.05), below the door, 0.9 m north of the outer wall
    position = np.array([-0.5, -1.0])
    rays = builder.plan_rays("A_0", plan, frame, position, 0.0)  # facing east, the wall
    assert rays.shape == (4,) and rays.dtype == np.float32
    np.testing.assert_allclose(rays * 2.0, [0.45, 2.0, 2.0, 0.9], atol=0.02)  # ahead, left, behind, right
    turned = builder.plan_rays("A_0", plan, frame, position, math.pi / 2)  # facing north: the wall on the right
    np.testing.assert_allclose(turned * 2.0, [2.0, 2.0, 0.9, 0.45], atol=0.02)
    out = builder.without_frames("A_0", plan, frame, position, 0.0, np.array([2.0, -1.0]))
    np.testing.assert_array_equal(out["plan_rays"], rays)
    assert "plan_rays" not in PolicyInputs(RELATIVE, 32).without_frames("A_0", plan, frame, position, 0.0,
                                                                          np.array([2.0, -1.0]))
    with pytest.raises(ValueError, match="plan_rays >= 0 and plan_ray_range > 0"):
        InputConfig(condition="relative", plan_rays=-1)


def test_route_ahead_pads_short_routes():
    route = np.array([[0.0, 0.0], [0.5, 0.0]])
    np.testing.assert_allclose(route_ahead(route, 4, 0.2), [[0.2, 0], [0.4, 0], [0.5, 0], [0.5, 0]])


def test_goal_vector_is_scaled_to_about_one():
    v = goal_vector(np.array([1.0, 1.0]), math.pi / 2, np.array([1.0, 4.0]))  # 3 m straight ahead
    np.testing.assert_allclose(v, [1.0, 0.0, math.tanh(0.6)], atol=1e-6)
    near = goal_vector(np.zeros(2), 0.0, np.array([0.0, -0.5]))  # 0.5 m to the right: kept in metres
    np.testing.assert_allclose(near, [0.0, -0.5, math.tanh(0.1)], atol=1e-6)


@pytest.mark.parametrize("with_depth_sensor", [False, True])
def test_training_and_rollout_inputs_are_equal_for_the_same_state(micro_world, tmp_path, with_depth_sensor):
    """A training sample and the agent's batch for the same frames, pose and goal hold the same inputs; with a
    depth sensor (model.depth_sensor) the batch adds the sensor's depths of the current frame, which the
    policy reads from the sample's last image in training."""
    cfg = SegmentConfig(context_size=3, horizon=8, image_size=32, goal_min_offset=1, inputs=RELATIVE)
    ds = FloNaDataset(micro_world)
    sampler = SegmentSampler(ds, cfg)
    scene, k = sampler.episodes("train")[0]
    traj = sampler.trajectory(scene, k)
    t, g = 5, 30
    sample = sampler.sample(scene, k, t, g)

    sensor = _depth_sensor(tmp_path) if with_depth_sensor else None
    policy = tiny_policy("loc", inputs=dataclasses.asdict(RELATIVE), depth_sensor=sensor)
    agent = FloDiffAgent(policy, context_size=3, image_size=32)
    frames = [ds.frame(scene, k, i) for i in range(t - 3, t + 1)]
    obs = Observation(0, True, scene, ds.floor_plan(scene), ds.map_frame(scene), frames[-1], frames[:-1],
                      traj[t, :2], float(trajectory_yaws(traj[t:t + 1])[0]), traj[g, :2])
    batch = agent.batch([obs])
    added = {"obs_tokens", "plan_token"} | ({"camera_depths"} if with_depth_sensor else set())
    assert set(batch) == set(sample) - {"waypoints", "distance", "obs_images", "floor_plan"} | added
    if with_depth_sensor:
        expected = policy.camera_depths(torch.from_numpy(sample["obs_images"][-1:]))
        torch.testing.assert_close(batch.pop("camera_depths"), expected, rtol=0, atol=1e-5)
    # the images' tokens, as the policy encodes the training sample's images
    tokens = policy.encode_frames(torch.from_numpy(sample["obs_images"]))
    plan_token = policy.encode_floor_plan(torch.from_numpy(sample["floor_plan"])[None])
    torch.testing.assert_close(batch.pop("obs_tokens")[0], tokens, rtol=0, atol=1e-5)
    torch.testing.assert_close(batch.pop("plan_token"), plan_token, rtol=0, atol=1e-5)
    for key, value in batch.items():
        if key == "heading_point":  # the data's look-at point vs one along the yaw: the same direction
            d1, d2 = sample[key] - sample["position"], value[0].numpy() - sample["position"]
            assert float(np.cross(d1, d2)) == pytest.approx(0.0, abs=1e-4)
            continue
        np.testing.assert_allclose(value[0].numpy(), sample[key], rtol=0, atol=1e-6, err_msg=key)


def test_off_path_samples_keep_their_episode_goal(tmp_path):
    from flona.config import compose
    from flona.data.generation import generate_world
    from conftest import MICRO_WORLD

    generate_world(tmp_path, compose("generate", [*MICRO_WORLD, "world.episodes.recovery_per_episode=2"]).world,
                   seed=0, workers=1, show_progress=False)
    ds = FloNaDataset(tmp_path)
    cfg = SegmentConfig(horizon=8, image_size=32, goal_min_offset=1, recovery_episodes=True, inputs=RELATIVE)
    sampler = SegmentSampler(ds, cfg)
    keys = sampler.episodes("train")
    off = [key for key in keys if key in sampler.recovery]
    assert off and len(off) < len(keys)
    rng = np.random.default_rng(0)
    for scene, k in off:
        info = sampler.recovery[(scene, k)]
        traj = sampler.trajectory(scene, k)
        t, g = sampler.draw_indices(rng, len(traj), info)
        assert g == info["frames_to_goal"] - 1
        s = sampler.sample(scene, k, t, g)
        np.testing.assert_allclose(s["goal"], info["goal"], atol=1e-6)
        # targets lie on the episode's own frames: the way back from the off-path pose
        np.testing.assert_allclose(s["waypoints"][0], sampler.labels(scene, k, t, g)[2][0])
    # without recovery_episodes they are left out
    assert len(SegmentSampler(ds, SegmentConfig(horizon=8, image_size=32)).episodes("train")) == len(keys) - len(off)
    dm = FloNaDataModule(str(tmp_path), horizon=8, image_size=32, goal_min_offset=1, recovery_episodes=True,
                         recovery_share=0.3, inputs=vars(RELATIVE), num_workers=0, segments_per_episode=4)
    dm.setup()
    counts = dm.train_set.segment_counts()
    is_off = np.array([key in dm.train_set.sampler.recovery for key in dm.train_set.episode_keys])
    assert counts[is_off].sum() / counts.sum() == pytest.approx(0.3, abs=0.1)


def test_fitted_action_range_covers_the_training_steps(micro_world):
    dm = FloNaDataModule(str(micro_world), horizon=8, image_size=32, goal_min_offset=1, num_workers=0)
    labels = dm.training_labels(256)
    waypoints = labels["waypoints"]
    assert waypoints.shape == (256, 8, 2) and "obs_images" not in labels and "floor_plan" not in labels
    policy = tiny_policy(normalizer=dict(fit=True))
    policy.fit_normalizer(labels)
    low, high = policy.normalizer.low, policy.normalizer.high
    assert (high - low < torch.tensor([7.5, 8.0])).all()  # tighter than the authors' fixed range
    encoded = policy.normalizer.encode(waypoints)
    assert encoded.abs().max() <= 1.0 / (1 + 2 * 0.1) + 1e-5  # the margin stays free on both sides
    torch.testing.assert_close(policy.normalizer.decode(encoded), waypoints, atol=1e-5, rtol=0)


def test_a_quantile_fit_leaves_rare_large_steps_outside_the_range():
    steps = torch.linspace(-0.5, 0.5, 1000).repeat(2, 1).T.reshape(-1, 1, 2)  # 1000 one-step chunks
    steps[0] = 20.0                                                          # one outlier step
    labels = {"waypoints": steps * 0.045}
    full, trimmed = tiny_policy(normalizer=dict(fit=True)), tiny_policy(normalizer=dict(fit=True, fit_quantile=0.01))
    full.fit_normalizer(labels)
    trimmed.fit_normalizer(labels)
    assert float(full.normalizer.high[0]) > 20.0                       # min to max: the outlier sets the range
    width = trimmed.normalizer.high - trimmed.normalizer.low
    torch.testing.assert_close(width, torch.full((2,), 0.98 * 1.2), atol=0.02, rtol=0)  # 1 %..99 %, 10 % margins


@pytest.mark.parametrize("value", [-0.1, 0.5])
def test_a_bad_fit_quantile_names_the_key(value):
    with pytest.raises(ValueError, match="model.normalizer.fit_quantile"):
        tiny_policy(normalizer=dict(fit=True, fit_quantile=value))


@pytest.mark.parametrize("key, value, match", [
    ("condition", "polar", "model.inputs.condition"), ("route_points", -1, "route_points"),
    ("route_spacing", 0.0, "route_spacing"), ("route_clearance", -0.1, "route_clearance")])
def test_bad_input_settings_name_the_key(key, value, match):
    with pytest.raises(ValueError, match=match):
        to_dataclass(InputConfig, {key: value}, "model.inputs")


@pytest.mark.parametrize("kw, match", [(dict(recovery_share=1.0), "recovery_share"),
                                       (dict(recovery_start_prob=1.5), "recovery_start_prob"),
                                       (dict(goal_min_offset=0), "goal_min_offset")])
def test_bad_sampling_settings_name_the_key(kw, match):
    with pytest.raises(ValueError, match=match):
        SegmentConfig(**kw)


def test_agent_context_restarts_after_a_recovery_turn(two_rooms):
    plan, frame = two_rooms
    policy = tiny_policy("loc", inputs=dataclasses.asdict(RELATIVE))
    images = [np.full((32, 32, 3), v, np.uint8) for v in (10, 60, 110, 160, 210)]

    def obs(new, current, recent, turned=False):
        return Observation(0, new, "A_0", plan, frame, images[current], [images[i] for i in recent],
                           np.array([-2.0, -1.0]), 0.0, np.array([2.0, -1.0]), turned=turned)

    for restart in (True, False):
        agent = FloDiffAgent(policy, context_size=3, image_size=32, restart_after_turn=restart)
        agent.batch([obs(True, 0, [])])
        agent.batch([obs(False, 3, [1, 2])])
        tokens = agent.batch([obs(False, 4, [], turned=True)])["obs_tokens"][0]
        expected = [4, 4, 4, 4] if restart else [1, 2, 3, 4]
        want = policy.encode_frames(torch.from_numpy(np.stack([agent.inputs.frame(images[i]) for i in expected])))
        torch.testing.assert_close(tokens, want, rtol=0, atol=1e-5, msg=f"restart_after_turn={restart}")


def test_regions_follow_the_route_graph_and_expert_routes_never_jump_walls():
    """Two free rooms touching only at a corner: 8-connected pixels would join them, the route graph (no
    corner cutting) does not, so an expert route between them is refused and never cuts the corner."""
    frame = MapFrame(100, 200, 0.05)  # 10 m x 5 m at 5 cm per pixel, one pixel per route cell
    plan = np.zeros((100, 200), np.uint8)
    plan[10:50, 10:100] = 255  # upper-left room
    plan[50:90, 100:190] = 255  # lower-right room: shares only the corner (50, 100) with the first
    grid = RouteGrid(plan, frame, radius=0.0, cell=0.05)
    a, b = frame.pixel_to_world(np.array([[50.0, 30.0], [150.0, 70.0]]))  # room centres, (col, row) pixels
    assert grid.labels[30, 50] != grid.labels[70, 150]
    assert grid.route(a, b, join=False) is None
    inside = grid.route(a, a + [1.0, 0.5], join=False)
    assert inside is not None and grid.grid.is_free(inside).all()


def test_the_route_prior_steps_along_the_cue_and_is_held_at_its_end(two_rooms):
    from flona.policies import route_reference, straight_line_reference

    plan, frame = two_rooms
    builder = PolicyInputs(RELATIVE, image_size=32)
    position, goal = np.array([-2.0, -1.0]), np.array([-2.0, 0.5])
    cue = torch.from_numpy(builder.route("A_0", plan, frame, position, math.pi / 2, goal))[None]
    prior = route_reference(cue, 8 * 0.25, horizon=40, spacing=0.045)[0]
    assert prior.shape == (40, 2)
    np.testing.assert_allclose(prior[:33, 0], 0.045 * np.arange(1, 34), atol=0.03)  # ahead, steps of 0.045 m
    np.testing.assert_allclose(prior[:, 1], 0.0, atol=0.03)
    np.testing.assert_allclose(prior[34:], np.repeat(cue[0, -1:].numpy() * 2.0, 6, axis=0), atol=1e-6)  # at the goal
    # an L-shaped cue: 0.1 m ahead, then left; steps keep their length around the corner
    corner = torch.tensor([[[0.1, 0.0], [0.1, 0.2], [0.1, 0.4]]]) / 0.6
    bent = route_reference(corner, 0.6, horizon=4, spacing=0.1)[0]
    torch.testing.assert_close(bent, torch.tensor([[0.1, 0.0], [0.1, 0.1], [0.1, 0.2], [0.1, 0.3]]))
    # the goal prior is the same construction on the straight line
    line = straight_line_reference(torch.zeros(1, 2), torch.zeros(1), torch.tensor([[0.0, 0.1]]), 3, 0.045)
    torch.testing.assert_close(line[0], torch.tensor([[0.0, 0.045], [0.0, 0.09], [0.0, 0.1]]))


def test_with_a_prior_the_policy_learns_and_samples_the_residual(monkeypatch):
    from flona.policies import route_reference
    from test_policy import make_batch

    policy = tiny_policy(action_prior="route", inputs=vars(RELATIVE))
    batch = make_batch()
    batch["route"] = torch.rand(4, 8, 2) * 0.5
    prior = route_reference(batch["route"], 2.0, batch["waypoints"].shape[1], 0.045)
    seen = []
    encode = policy.normalizer.encode
    monkeypatch.setattr(policy.normalizer, "encode", lambda w: seen.append(w) or encode(w))
    policy(batch)
    torch.testing.assert_close(seen[0], batch["waypoints"] - prior)  # the training target is the residual
    monkeypatch.setattr(policy.normalizer, "decode", lambda x: torch.zeros_like(x))
    chunk = policy.predict_action_chunk(batch, num_samples=2, frame="robot")
    torch.testing.assert_close(chunk, prior)  # a zero residual follows the route
    # the fitted range is the residual's
    policy.fit_normalizer({**batch, "waypoints": prior})
    assert (policy.normalizer.high - policy.normalizer.low).max() < 0.01


@pytest.mark.parametrize("overrides, match", [
    (dict(action_prior="planner"), "model.action_prior must be one of"),
    (dict(variant="loc_diff", action_prior="route", inputs=vars(RELATIVE)), "loc_diff masks"),
    (dict(action_prior="route"), "needs the route cue"),
    (dict(action_prior="route", inputs={**vars(RELATIVE), "route_points": 1}), "must reach as far as the horizon"),
    (dict(variant="naive", action_prior="goal"), "naive variant"),
])
def test_bad_action_priors_name_the_key(overrides, match):
    with pytest.raises(ValueError, match=match):
        tiny_policy(**overrides)


def _observation(plan, frame, position, yaw, goal, **kw):
    return Observation(key=0, new_episode=kw.pop("new_episode", False), scene="A_0", floor_plan=plan,
                       map_frame=frame, image=None, recent_frames=[], position=np.asarray(position, float),
                       yaw=yaw, goal=np.asarray(goal, float), **kw)


def test_bump_memory_sends_the_route_around_where_the_robot_bumped(two_rooms):
    """In the left room, 3 m straight to the goal; after a bump straight ahead the route cue bends round it."""
    from flona.evaluation.agents import RouteAgent
    from flona.evaluation.route_memory import RouteMemory

    plan, frame = two_rooms
    inputs = PolicyInputs(RELATIVE, image_size=32)
    memory = RouteMemory(inputs, radius=0.3, weight=50.0)
    start, goal = np.array([-2.6, -1.0]), np.array([-0.4, -1.0])
    first = _observation(plan, frame, start, 0.0, goal, new_episode=True)
    assert memory.route_grids([first]) == [None]  # no bump yet: the scene's grid
    straight = inputs.route("A_0", plan, frame, start, 0.0, goal)
    np.testing.assert_allclose(straight[:, 1], 0.0, atol=0.02)
    # blocked going +x, then turned 90 deg clockwise (yaw +90): the bump lies 90 deg to the right of the heading
    bumped = _observation(plan, frame, start, math.pi / 2, goal, turned=True, bump_bearing=-math.pi / 2)
    (grid,) = memory.route_grids([bumped])
    np.testing.assert_allclose(memory.bumps(0), [start + [0.18, 0.0]], atol=1e-9)
    around = inputs.route("A_0", plan, frame, start, 0.0, goal, grid) * 2.0  # robot frame, metres, yaw 0
    assert np.abs(around[:4, 1]).max() > 0.25  # it leaves the straight line to pass the bump
    assert np.linalg.norm(inputs.route("A_0", plan, frame, start, 0.0, goal) - straight) == 0  # the scene's kept
    memory.route_grids([_observation(plan, frame, start, 0.0, goal, new_episode=True)])
    assert memory.bumps(0) == []  # a new episode starts with none
    # the route follower drives exactly that cue, 0.045 m steps
    agent = RouteAgent(RELATIVE, horizon=8, spacing=0.045, bump_radius=0.3)
    (steps,) = agent.plan([first])
    np.testing.assert_allclose(steps, start + np.stack([0.045 * np.arange(1, 9), np.zeros(8)], -1), atol=0.03)  # cell centres
    with pytest.raises(ValueError, match="bump_radius"):
        RouteMemory(inputs, radius=-1.0)
    with pytest.raises(ValueError, match="route cue"):
        RouteAgent(InputConfig(condition="absolute"))


@pytest.mark.parametrize("accumulate, expected", [(False, [50.0]), (True, [50.0, 100.0])])
def test_repeated_bumps_add_up_with_accumulate_bumps(two_rooms, monkeypatch, accumulate, expected):
    """The same bump twice: the cells near it cost the bump weight once (the default: the second changes nothing,
    so the grid is not rebuilt) or once per bump."""
    from flona.evaluation.route_memory import RouteMemory
    from flona.planning.route import RouteGrid

    plan, frame = two_rooms
    penalties = []
    with_penalty = RouteGrid.with_penalty
    monkeypatch.setattr(RouteGrid, "with_penalty", lambda grid, extra: penalties.append(extra.max())
                        or with_penalty(grid, extra))
    memory = RouteMemory(PolicyInputs(RELATIVE, image_size=32), radius=0.3, weight=50.0,
                         accumulate_bumps=accumulate)
    start, goal = np.array([-2.6, -1.0]), np.array([-0.4, -1.0])
    memory.route_grids([_observation(plan, frame, start, 0.0, goal, new_episode=True)])
    for _ in range(2):
        memory.route_grids([_observation(plan, frame, start, math.pi / 2, goal, turned=True,
                                         bump_bearing=-math.pi / 2)])
    assert penalties == expected


def test_sightings_send_the_route_around_furniture_before_the_robot_reaches_it(two_rooms):
    """A box the floor plan does not show, 1.2 m ahead in the left room: the oracle sensor sees it from the start
    and the route cue bends round it at once; a sighting of a floor-plan wall changes nothing."""
    from flona.evaluation.route_memory import OracleObstacles, RouteMemory

    plan, frame = two_rooms
    trav = plan.copy()
    box = frame.world_to_index(np.array([[-1.6, -1.3], [-1.3, -0.7]]))
    trav[box[0][0]:box[0][1], box[1][0]:box[1][1]] = 0  # x in [-1.6, -1.3], y in [-1.3, -0.7]
    inputs = PolicyInputs(RELATIVE, image_size=32)
    sensor = OracleObstacles({"A_0": (trav, frame)}, fov=45.0, columns=40, max_range=3.0)
    memory = RouteMemory(inputs, sensor=sensor)
    start, goal = np.array([-2.8, -1.0]), np.array([-0.4, -1.0])
    straight = inputs.route("A_0", plan, frame, start, 0.0, goal) * 2.0
    assert np.abs(straight[:, 1]).max() < 0.03  # the floor plan alone: straight through the box (cell centres)
    (grid,) = memory.route_grids([_observation(plan, frame, start, 0.0, goal, new_episode=True)])
    around = inputs.route("A_0", plan, frame, start, 0.0, goal, grid) * 2.0
    assert np.abs(around[:6, 1]).max() > 0.3  # round the box, seen 1.2 m ahead, before any bump
    point = np.array([[-1.6, -1.0]])  # a sighting marks cells seen_radius (0.25 m) round it, or the radius given
    default, wide = (inputs.sighting_penalty("A_0", plan, frame, point, r) for r in (None, 0.5))
    assert 0 < (default > 0).sum() < (wide > 0).sum() and (wide >= default).all()
    with pytest.raises(ValueError, match="evaluation.obstacles.radius"):
        RouteMemory(inputs, sensor=sensor, sighting_radius=-0.1)
    # looking at the far wall only (the box behind): nothing new, the scene's own grid
    fresh = RouteMemory(inputs, sensor=sensor)
    (grid,) = fresh.route_grids([_observation(plan, frame, np.array([-1.0, -1.0]), 0.0, goal, new_episode=True)])
    assert grid is None and sensor.distances([_observation(plan, frame, np.array([-1.0, -1.0]), 0.0, goal)]
                                             ).min() < 3.0  # the wall at x = 0 is seen, and left out


def test_sightings_from_frames_between_plans_and_confirmed_by_several_views(two_rooms):
    """The box of the test above: a frame passed on the way (Observation.between) is read at its own pose, and
    with min_views=2 one view is not enough, two views are."""
    from flona.evaluation.route_memory import OracleObstacles, RouteMemory

    plan, frame = two_rooms
    trav = plan.copy()
    box = frame.world_to_index(np.array([[-1.6, -1.3], [-1.3, -0.7]]))
    trav[box[0][0]:box[0][1], box[1][0]:box[1][1]] = 0
    inputs = PolicyInputs(RELATIVE, image_size=32)
    sensor = OracleObstacles({"A_0": (trav, frame)}, fov=45.0, columns=40, max_range=3.0)
    start, goal = np.array([-2.8, -1.0]), np.array([-0.4, -1.0])
    away = _observation(plan, frame, start, np.pi, goal, new_episode=True)  # facing away: the box is not in view
    looked = _observation(plan, frame, start, np.pi, goal, new_episode=True, between=[((*start, 0.0), None)])
    assert RouteMemory(inputs, sensor=sensor).route_grids([away]) == [None]
    assert RouteMemory(inputs, sensor=sensor).route_grids([looked]) == [None]  # frames_between=0: not read
    (grid,) = RouteMemory(inputs, sensor=sensor, frames_between=1).route_grids([looked])
    assert np.abs(inputs.route("A_0", plan, frame, start, 0.0, goal, grid)[:6, 1] * 2.0).max() > 0.3
    once = _observation(plan, frame, start, 0.0, goal, new_episode=True)
    confirmed = RouteMemory(inputs, sensor=sensor, min_views=2)
    assert confirmed.route_grids([once]) == [None]  # one view of the box
    (grid,) = confirmed.route_grids([_observation(plan, frame, start + [0.3, 0.0], 0.0, goal)])
    assert grid is not None  # seen again from 0.3 m on: marked
    with pytest.raises(ValueError, match="min_views"):
        RouteMemory(inputs, sensor=sensor, min_views=0)


def test_a_false_sighting_that_later_views_see_through_is_cleared_with_pass_weight(two_rooms):
    """A sensor that once reports a phantom 1 m ahead and then sees 2.5 m clear through the same place: with
    pass_weight=1 the later view's free rays cancel the phantom's cells (the route is straight again); with 0
    the phantom stays. A real box, seen twice, stays marked either way: rays stop at it."""
    from flona.evaluation.route_memory import OracleObstacles, RouteMemory

    plan, frame = two_rooms
    inputs = PolicyInputs(RELATIVE, image_size=32)
    start, goal = np.array([-2.8, -1.0]), np.array([-0.4, -1.0])

    class Scripted:
        angles = np.radians(np.linspace(20, -20, 9))

        def __init__(self, *readings):
            self.readings = list(readings)

        def distances(self, observations):
            return np.stack([np.full(len(self.angles), self.readings.pop(0)) for _ in observations])

    def lateral(memory, *poses):
        grid = None
        for i, x in enumerate(poses):
            (grid,) = memory.route_grids([_observation(plan, frame, np.array([x, -1.0]), 0.0, goal,
                                                       new_episode=i == 0)])
        return np.abs(inputs.route("A_0", plan, frame, start, 0.0, goal, grid)[:8, 1] * 2.0).max()

    assert lateral(RouteMemory(inputs, sensor=Scripted(1.0)), -2.8) > 0.2  # the phantom bends the route
    assert lateral(RouteMemory(inputs, sensor=Scripted(1.0, 2.5), pass_weight=1.0), -2.8, -2.8) < 0.03
    assert lateral(RouteMemory(inputs, sensor=Scripted(1.0, 2.5)), -2.8, -2.8) > 0.2
    trav = plan.copy()
    box = frame.world_to_index(np.array([[-1.6, -1.3], [-1.3, -0.7]]))
    trav[box[0][0]:box[0][1], box[1][0]:box[1][1]] = 0
    oracle = OracleObstacles({"A_0": (trav, frame)}, fov=45.0, columns=40, max_range=3.0)
    assert lateral(RouteMemory(inputs, sensor=oracle, pass_weight=1.0), -2.8, -2.5) > 0.3
    with pytest.raises(ValueError, match="pass_weight"):
        RouteMemory(inputs, sensor=oracle, pass_weight=-1.0)


def test_a_sighting_must_lie_plan_margin_short_of_the_floor_plans_wall(two_rooms):
    """A reading 0.45 m short of the plan's wall is a sighting at the default margin (0.3 m), not at 0.6 m
    (evaluation.obstacles.plan_margin); one 0.7 m short is one at both."""
    from flona.planning.raycast import RayCaster

    plan, frame = two_rooms
    inputs = PolicyInputs(RELATIVE, image_size=32)
    pose, angles = np.array([[-2.8, -1.0, 0.0]]), np.radians([10.0, 0.0, -10.0])
    wall = RayCaster(plan, frame, 10.0).cast(pose[:, :2], pose[:, 2:3] + angles[None])[0]
    assert (wall < RELATIVE.seen_range).all(), "the inner wall should be in range"
    for short, margin, kept in ((0.45, None, 3), (0.45, 0.6, 0), (0.7, 0.6, 3), (0.7, 0.3, 3)):
        seen = inputs.sightings("A_0", plan, frame, pose, angles, (wall - short)[None], plan_margin=margin)
        assert len(seen) == kept, (short, margin)
    with pytest.raises(ValueError, match="plan_margin"):
        from flona.evaluation.route_memory import RouteMemory

        RouteMemory(inputs, plan_margin=-0.1)


def test_perfect_sightings_from_past_poses_and_the_seen_route_map(two_rooms):
    """Training's sightings (rays on the traversability map from past poses): the box is seen, the plan's own
    walls left out; planned on what was seen alone (route_map=seen) the walls count too."""
    import dataclasses

    plan, frame = two_rooms
    trav = plan.copy()
    box = frame.world_to_index(np.array([[-1.6, -1.3], [-1.3, -0.7]]))
    trav[box[0][0]:box[0][1], box[1][0]:box[1][1]] = 0
    inputs = PolicyInputs(dataclasses.replace(RELATIVE, seen_every=16), image_size=32)
    towards_box = inputs.seen_from("A_0", plan, trav, frame, np.array([[-2.8, -1.0, 0.0]]), fov=45.0)
    on_box = np.abs(towards_box[:, 0] + 1.6) < 0.05  # its near face (the outer columns pass it, to the wall)
    assert on_box.sum() >= 20 and np.abs(towards_box[on_box, 1] + 1.0).max() < 0.31
    assert inputs.sighting_penalty("A_0", plan, frame, towards_box).any()
    facing_wall = np.array([[-2.8, -1.0, np.pi]])  # the outer wall 0.1 m behind the start
    assert len(inputs.seen_from("A_0", plan, trav, frame, facing_wall, fov=45.0)) == 0  # the plan's own wall
    seen_only = PolicyInputs(dataclasses.replace(RELATIVE, route_map="seen"), image_size=32)
    towards_wall = seen_only.seen_from("A_0", plan, trav, frame, facing_wall, fov=45.0)
    assert len(towards_wall) == 40 and seen_only.sighting_penalty("A_0", plan, frame, towards_wall).any()  # news
    # with nothing seen the seen map's route runs straight through the wall at x = 0, the plan's through the door
    start, goal = np.array([-1.0, -1.0]), np.array([1.0, -1.0])
    straight = seen_only.route("A_0", plan, frame, start, 0.0, goal) * 2.0
    assert np.abs(straight[:4, 1]).max() < 0.03
    assert np.abs(inputs.route("A_0", plan, frame, start, 0.0, goal)[:4, 1] * 2.0).max() > 0.3
    with pytest.raises(ValueError, match="route_map"):
        InputConfig(condition="relative", route_map="walls")


def test_training_route_cues_go_round_what_was_seen_on_the_way(micro_world):
    from flona.data.reader import FloNaDataset
    from flona.data.segments import SegmentConfig, SegmentSampler

    ds = FloNaDataset(micro_world)
    plain = SegmentSampler(ds, SegmentConfig(horizon=8, image_size=32, inputs=RELATIVE))
    import dataclasses

    seen = SegmentSampler(ds, SegmentConfig(horizon=8, image_size=32,
                                            inputs=dataclasses.replace(RELATIVE, seen_every=16)))
    scene = ds.scenes("val")[0].name  # the micro world's furniture is in view there
    changed = 0
    for k in ds.trajectory_ids(scene)[:3]:
        T = len(ds.trajectory(scene, k))
        for t in range(0, T - 2, 16):
            a = plain.sample(scene, k, t, T - 1, images=False)["route"]
            b = seen.sample(scene, k, t, T - 1, images=False)["route"]
            changed += not np.allclose(a, b)
            if seen.seen_route_grid(scene, k, t, ds.trajectory(scene, k)[t, :2],
                                    ds.trajectory(scene, k)[T - 1, :2]) is None:
                assert np.allclose(a, b)  # nothing seen on the way: the plan's own cue
    assert changed > 0


def test_samples_carry_the_obstacle_depths_of_their_current_frame(micro_world):
    """data.obstacle_columns: each sample's obstacle_depths are the rays of its frame t's columns cast on the
    traversability map from the true pose (capped at the sighting range); furniture makes some nearer than the
    floor plan's walls; without the head the key is absent, and a bad count is refused."""
    from flona.planning.raycast import RayCaster, column_angles

    ds = FloNaDataset(micro_world)
    sampler = SegmentSampler(ds, SegmentConfig(horizon=8, image_size=32, inputs=RELATIVE, obstacle_columns=12))
    plain = SegmentSampler(ds, SegmentConfig(horizon=8, image_size=32, inputs=RELATIVE))
    scene = ds.scenes("val")[0].name  # the micro world's furniture is in view there
    cap = RELATIVE.seen_range + RELATIVE.plan_margin
    frame, plan = ds.map_frame(scene), ds.floor_plan(scene)
    walls = RayCaster(plan, frame, cap)
    nearer = 0
    for k in ds.trajectory_ids(scene)[:3]:
        traj = ds.trajectory(scene, k)
        for t in range(0, len(traj) - 2, 16):
            sample = sampler.sample(scene, k, t, len(traj) - 1)
            depths = sample["obstacle_depths"]
            assert depths.shape == (12,) and depths.dtype == np.float32 and (depths <= cap + 1e-6).all()
            rays = trajectory_yaws(traj[t:t + 1])[0] + column_angles(12, 45.0)
            on_plan = walls.cast(traj[t:t + 1, :2], rays[None])[0]
            assert (depths <= on_plan + 0.02).all()  # the traversability map holds the plan's walls too
            nearer += int((depths < on_plan - 0.1).any())
            assert "obstacle_depths" not in plain.sample(scene, k, t, len(traj) - 1)
    assert nearer > 0
    with pytest.raises(ValueError, match="data.obstacle_columns"):
        SegmentConfig(obstacle_columns=-2)


def test_look_first_turns_the_robot_before_it_moves_out_of_view():
    from flona.evaluation.agents import look_first

    position = np.array([1.0, 2.0])
    ahead = position + np.stack([0.045 * np.arange(1, 17), np.zeros(16)], -1)  # straight on: in view, kept
    assert look_first(ahead, position, 0.0, np.radians(22.5)) is ahead
    left = position + np.stack([np.zeros(16), 0.045 * np.arange(1, 17)], -1)  # 90 deg to the left: out of view
    turned = look_first(left, position, 0.0, np.radians(22.5))
    assert turned.shape == left.shape and np.linalg.norm(turned[-1] - position) == pytest.approx(0.032)
    assert np.allclose(np.arctan2(*(turned[0] - position)[::-1]), np.pi / 2)  # a few mm towards the way it leads
    assert look_first(left, position, np.pi / 2, np.radians(22.5)) is left  # already facing it


def test_loc_astar_with_bump_memory_plans_round_its_bump(two_rooms):
    from flona.evaluation.agents import LocAStarAgent

    plan, frame = two_rooms
    start, goal = np.array([-2.6, -1.0]), np.array([-0.4, -1.0])
    plain, memory = LocAStarAgent(), LocAStarAgent(bump_radius=0.3)
    first = _observation(plan, frame, start, 0.0, goal, new_episode=True)
    assert np.allclose(plain.plan([first])[0], memory.plan([first])[0])  # no bump yet: the paper's Loc-A*
    bumped = _observation(plan, frame, start, math.pi / 2, goal, turned=True, bump_bearing=-math.pi / 2)
    around = memory.plan([bumped])[0]
    assert np.abs(around[:, 1] + 1.0).max() > 0.25  # leaves the straight line to pass the bump
    assert np.abs(plain.plan([bumped])[0][:, 1] + 1.0).max() < 0.05  # the plain one drives on into it
    again = memory.plan([_observation(plan, frame, start, 0.0, goal, new_episode=True)])[0]
    assert np.allclose(again, plain.plan([first])[0])  # a new episode forgets


def test_waypoints_beyond_the_free_space_a_frame_shows():
    from flona.evaluation.route_memory import waypoints_beyond_view

    angles = np.radians(np.linspace(20, -20, 9))  # 45 deg of view, x ahead, y to the left
    seen = np.full(9, 3.0)
    seen[4] = 1.0  # the middle column sees something 1 m ahead
    ahead = np.stack([np.linspace(0.1, 1.6, 16), np.zeros(16)], -1)  # 0.1 m apart, straight ahead
    aside = np.stack([np.linspace(0.1, 1.6, 16), np.linspace(0.0, 1.0, 16)], -1)  # bearing 32 deg: out of view
    counts = waypoints_beyond_view(np.stack([ahead, aside]), angles, seen, margin=0.2)
    assert counts.tolist() == [8, 0]  # ahead: 0.9 m on (past a margin short of 1 m); aside: never in view
    assert waypoints_beyond_view(ahead[None], angles, np.full(9, 3.0), 0.2).tolist() == [0]


STEPS = torch.linspace(0.045, 1.44, 32)
STRAIGHT = torch.stack([STEPS, torch.zeros(32)], -1)  # (32, 2) robot-frame metres
ROUND_LEFT = torch.stack([STEPS, 0.6 * torch.clamp(STEPS / 0.8, max=1.0)], -1)  # 0.6 m to the left
ROUND_RIGHT = ROUND_LEFT * torch.tensor([1.0, -1.0])


class SplitPolicy(torch.nn.Module):
    """Two samples per plan, straight ahead and round to the left; its route chunk goes round to the right."""
    inputs_cfg, plan_token_source = RELATIVE, "plan"

    def encode_frames(self, frames):
        return frames.mean(dim=(2, 3))

    def encode_floor_plan(self, floor_plan):
        return floor_plan.mean(dim=(2, 3))

    def predict_action_chunk(self, batch, num_samples=1, generator=None, frame="robot", average=True):
        samples = torch.stack([STRAIGHT, ROUND_LEFT]).expand(len(batch["yaw"]), 2, 32, 2)
        return samples.mean(1) if average else samples

    def route_chunk(self, batch):
        return ROUND_RIGHT.expand(len(batch["yaw"]), 32, 2)


def test_flodiff_agent_keeps_the_samples_that_stay_in_the_free_space(two_rooms):
    """Two samples split round a box 1.2 m ahead that the oracle sensor sees: the mean of both runs into it,
    sample_choice=clear keeps the one that goes round; without a sensor it is refused."""
    from flona.evaluation.route_memory import OracleObstacles

    plan, frame = two_rooms
    trav = plan.copy()
    box = frame.world_to_index(np.array([[-1.6, -1.3], [-1.3, -0.7]]))
    trav[box[0][0]:box[0][1], box[1][0]:box[1][1]] = 0  # x in [-1.6, -1.3], y in [-1.3, -0.7]
    sensor = OracleObstacles({"A_0": (trav, frame)}, fov=45.0, columns=40, max_range=3.0)
    start, goal = np.array([-2.8, -1.0]), np.array([-0.4, -1.0])
    obs = dataclasses.replace(_observation(plan, frame, start, 0.0, goal, new_episode=True),
                              image=np.zeros((32, 32, 3), np.uint8))
    plans = {choice: FloDiffAgent(SplitPolicy(), context_size=0, image_size=32, num_samples=2, policy_batch_size=8,
                                  sensor=sensor, sample_choice=choice).plan([obs])[0]
             for choice in ("mean", "clear")}
    np.testing.assert_allclose(plans["mean"] - start, ((STRAIGHT + ROUND_LEFT) / 2).numpy(), atol=1e-6)
    np.testing.assert_allclose(plans["clear"] - start, ROUND_LEFT.numpy(), atol=1e-6)
    with pytest.raises(ValueError, match="evaluation.obstacles.sensor"):
        FloDiffAgent(SplitPolicy(), image_size=32, sample_choice="clear")
    with pytest.raises(ValueError, match="evaluation.sample_choice"):
        FloDiffAgent(SplitPolicy(), image_size=32, sensor=sensor, sample_choice="best")


def test_bump_veto_drops_the_samples_that_lead_into_a_bump(two_rooms):
    """A bump 1 m ahead: the straight sample passes through it and is dropped, the one round the left kept; right
    after a bump at the robot's nose every sample starts within bump_radius of it and the plan is the route cue."""
    plan, frame = two_rooms
    start, goal = np.array([-2.8, -1.0]), np.array([-0.4, -1.0])

    def observe(position, **kw):
        return dataclasses.replace(_observation(plan, frame, position, 0.0, goal, **kw), image=np.zeros((32, 32, 3),
                                                                                                    np.uint8))

    agent = FloDiffAgent(SplitPolicy(), context_size=0, image_size=32, num_samples=2, policy_batch_size=8,
                         bump_radius=0.3, bump_veto=True)
    free = agent.plan([observe(start, new_episode=True)])[0]  # no bump yet: the mean of both
    np.testing.assert_allclose(free - start, ((STRAIGHT + ROUND_LEFT) / 2).numpy(), atol=1e-6)
    agent.plan([observe(start + [0.82, 0.0], turned=True, bump_bearing=0.0)])  # bumped at x = start + 1.0
    np.testing.assert_allclose(agent.plan([observe(start)])[0] - start, ROUND_LEFT.numpy(), atol=1e-6)
    np.testing.assert_allclose(agent.plan([observe(start, turned=True, bump_bearing=0.0)])[0] - start,
                               ROUND_RIGHT.numpy(), atol=1e-6)
    plain = FloDiffAgent(SplitPolicy(), context_size=0, image_size=32, num_samples=2, policy_batch_size=8,
                         bump_radius=0.3)
    plain.plan([observe(start + [0.82, 0.0], new_episode=True, turned=True, bump_bearing=0.0)])
    np.testing.assert_allclose(plain.plan([observe(start)])[0] - start, ((STRAIGHT + ROUND_LEFT) / 2).numpy(),
                               atol=1e-6)  # without the veto the mean still runs into it
    with pytest.raises(ValueError, match="evaluation.bump_veto"):
        FloDiffAgent(SplitPolicy(), image_size=32, bump_veto=True)
