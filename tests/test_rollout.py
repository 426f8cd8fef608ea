import json
import math

import numpy as np
import pytest
import torch

from flona.config import compose, to_dataclass
from flona.evaluation import (EpisodeSpec, GroundTruthPose, NoisyPose, Observation, RolloutProtocol, SceneAssets,
                              completed_episodes, evaluate_episodes, make_pose_source, recompute_metrics,
                              run_episodes, scalars)
from flona.evaluation.agents import FloDiffAgent, LocAStarAgent
from flona.evaluation.episode import EpisodeRun, episode_seed, plan_seed
from flona.planning.grid import PlanningGrid, free_space, largest_component
from flona.planning.paths import path_length, plan_path
from flona.scenes import Scene, generate_scene
from flona.sim.agent import AgentBody
from flona.sim.camera import CameraConfig
from flona.sim.world import SimWorld
from test_policy import tiny_policy

CAMERA = CameraConfig(resolution=32)
OFFICIAL = dict(executed_steps=20, turn_direction="random", max_path_length=None, max_replans=90,
                max_stalled_plans=None, collision_check="traversability")


def without_furniture(scene: Scene) -> Scene:
    return Scene(scene.name, scene.size_class, scene.seed, scene.layout,
                 [p for p in scene.parts if p.kind != "furniture"])


def sample_episodes(name: str, assets: SceneAssets, n: int, seed: int = 0) -> list[EpisodeSpec]:
    """Start/goal pairs >= 2.5 m apart on the traversability map, with the A* expert path."""
    rng = np.random.default_rng(seed)
    grid = PlanningGrid.from_free_space(free_space(assets.trav_map, 0.18, 0.01), assets.frame, 0.05)
    points = assets.frame.index_to_world(*np.nonzero(largest_component(free_space(assets.trav_map, 0.25, 0.01))))
    episodes = []
    while len(episodes) < n:
        a, b = points[rng.integers(len(points), size=2)]
        path = plan_path(grid, a, b) if np.linalg.norm(a - b) >= 2.5 else None
        if path is not None:
            yaw = math.atan2(path[1, 1] - path[0, 1], path[1, 0] - path[0, 0])
            episodes.append(EpisodeSpec(name, len(episodes), (a[0], a[1], yaw), tuple(b), path_length(path),
                                        expert_path=path))
    return episodes


@pytest.fixture(scope="module")
def empty_scene(layout_cfg, furniture_cfg):
    """A furniture-free medium scene (walls and wall decor only) and four episodes in it."""
    assets = SceneAssets.build(without_furniture(generate_scene("E_0", "medium", 3, layout_cfg, furniture_cfg)))
    return {"E_0": assets}, sample_episodes("E_0", assets, 4)


@pytest.fixture(scope="module")
def furnished_scene(layout_cfg, furniture_cfg):
    assets = SceneAssets.build(generate_scene("F_0", "medium", 3, layout_cfg, furniture_cfg))
    return {"F_0": assets}, sample_episodes("F_0", assets, 4, seed=1)


def test_loc_astar_gt_reaches_the_goal_without_furniture(empty_scene):
    scenes, episodes = empty_scene
    for protocol in (RolloutProtocol(), RolloutProtocol(**OFFICIAL)):
        results = run_episodes(LocAStarAgent(), GroundTruthPose(), episodes, scenes, protocol, CAMERA, batch_size=3)
        for r in results:
            assert r.end_reason == "reached", (protocol.collision_check, r.record())
            assert r.final_distance < protocol.stop_distance
            assert r.path_length <= r.spec.shortest_path_length + 0.1
            assert np.allclose(r.states[0, :2], r.spec.start[:2])


class RecordingPose(GroundTruthPose):
    """The true pose; records what the rollout hands it between estimates."""

    uses_images, frames_between = True, 3

    def __init__(self):
        self.calls = []

    def estimate(self, true_x, true_y, true_yaw, image=None, between=()):
        self.calls.append(((true_x, true_y, true_yaw), image, list(between)))
        return super().estimate(true_x, true_y, true_yaw, image)


def test_a_pose_source_gets_frames_of_the_waypoints_passed_since_its_last_estimate(empty_scene):
    scenes, episodes = empty_scene
    source = RecordingPose()
    run_episodes(LocAStarAgent(), source, episodes[:1], scenes, RolloutProtocol(), CAMERA, batch_size=1)
    (first, _, none), (second, image, between) = source.calls[:2]
    assert none == [] and len(between) == 3  # 16 waypoints passed: every 4th but the current one
    poses = [pose for pose, _ in between]
    with SimWorld(CAMERA) as world:
        world.load_scene(scenes["E_0"].scene)
        assert np.array_equal(between[1][1], world.render(*poses[1])) and np.array_equal(image, world.render(*second))
    steps = np.diff(np.array([first, *poses, second])[:, :2], axis=0)
    assert np.allclose(np.hypot(*steps[1:].T), np.hypot(*steps[1:].T).mean(), atol=0.01)  # evenly spread, in order
    assert (steps[:, 0] * (np.array(second[:2]) - first[:2])[0] + steps[:, 1] * (np.array(second[:2]) - first[:2])[1]
            > 0).all()


def test_frames_between_are_placed_by_odometry_from_the_estimate():
    from flona.evaluation.rollout import in_estimate_frame

    true, past = (1.0, 2.0, 0.0), (0.5, 2.0, 0.1)  # 0.5 m behind, turned by 0.1 rad
    assert np.allclose(in_estimate_frame(true, true, past), past)
    # an estimate 1 m off and turned a quarter: the past pose is 0.5 m behind the estimate's heading
    assert np.allclose(in_estimate_frame((0.0, 0.0, np.pi / 2), true, past), (0.0, -0.5, np.pi / 2 + 0.1))


def wall_at(x_wall: float):
    return lambda x, y: x >= x_wall


def straight_plan(x0: float, n: int = 32, spacing: float = 0.045) -> np.ndarray:
    return np.stack([x0 + spacing * np.arange(1, n + 1), np.zeros(n)], -1)


def test_turns_are_clockwise_on_the_floor_plan_under_the_paper_protocol():
    spec = EpisodeSpec("S", 0, (0.95, 0.0, 0.0), (5.0, 0.0), 4.05)
    run = EpisodeRun(spec, RolloutProtocol(), wall_at(1.0), np.random.default_rng(0))
    run.execute(straight_plan(0.95), run.pose)
    states = np.array(run.states)
    hit = int(np.argmax(states[:, 4]))
    turns = states[hit + 1:]
    # stopped at the last free sub-step; then 45 deg (still blocked), 90 deg (free) and a re-plan
    assert states[hit, 0] < 1.0 and np.allclose(states[hit:, :2], states[hit, :2])
    yaws = np.degrees(np.arctan2(turns[:, 3] - turns[:, 1], turns[:, 2] - turns[:, 0]))
    assert yaws == pytest.approx([45.0, 90.0]) and turns[:, 4].tolist() == [1, 0]
    # yaw increasing: from +x (right on the map image) towards +y (down on it), i.e. clockwise there
    assert turns[-1, 3] > turns[-1, 1] and not run.done and run.yaw == pytest.approx(math.pi / 2)
    # the bumper's reading: the blocked step went 90 deg to the right of the heading now
    assert run.turned and run.bump_bearing == pytest.approx(-math.pi / 2)
    run.execute(np.array([[run.x - 0.045, run.y]]), run.pose)  # a free plan (away from the wall) forgets it
    assert not run.turned and run.bump_bearing is None


def test_random_turns_use_the_episode_rng():
    spec = EpisodeSpec("S", 0, (0.95, 0.0, 0.0), (5.0, 0.0), 4.05)
    directions = set()
    for seed in range(8):
        run = EpisodeRun(spec, RolloutProtocol(turn_direction="random"), wall_at(1.0), np.random.default_rng(seed))
        run.execute(straight_plan(0.95), run.pose)
        directions.add(np.sign(run.yaw))
    assert directions == {-1.0, 1.0}


def test_a_blocked_agent_ends_its_episode():
    spec = EpisodeSpec("S", 0, (0.0, 0.0, 0.0), (5.0, 0.0), 5.0)
    run = EpisodeRun(spec, RolloutProtocol(), lambda x, y: True, np.random.default_rng(0))
    run.execute(straight_plan(0.0), run.pose)
    result = run.result()
    assert result.end_reason == "blocked" and result.collisions == 1 + 8 and len(result.states) == 1 + 1 + 8
    assert result.path_length == 0.0


def test_plans_run_relative_to_the_robot_when_the_estimate_is_off():
    spec = EpisodeSpec("S", 0, (0.0, 0.0, 0.0), (5.0, 5.0), 7.1)
    run = EpisodeRun(spec, RolloutProtocol(), lambda x, y: False, np.random.default_rng(0))
    estimate = (0.5, -0.2, math.pi / 2)  # believes it is elsewhere, facing +y
    plan = np.array(estimate[:2]) + 0.045 * np.arange(1, 33)[:, None] * [0.0, 1.0]  # straight ahead
    run.execute(plan, estimate)
    states = np.array(run.states)
    # straight ahead of the true pose (+x), 16 waypoints of 0.045 m, no jump to the believed position
    assert np.allclose(states[:, 1], 0.0) and np.allclose(np.diff(states[:, 0]), 0.009)
    assert run.x == pytest.approx(16 * 0.045) and len(states) == 1 + 16 * 5


def test_loc_astar_plans_from_an_estimate_off_the_free_space(empty_scene):
    scenes, episodes = empty_scene
    a = scenes["E_0"]
    wall = a.frame.index_to_world(*[v[0] for v in np.nonzero(a.floor_plan == 0)])  # a pixel of a wall
    obs = Observation(0, True, "E_0", a.floor_plan, a.frame, None, [], wall, 0.0, np.array(episodes[0].goal), 0)
    (plan,) = LocAStarAgent().plan([obs])
    steps = np.linalg.norm(np.diff(np.concatenate([wall[None], plan]), axis=0), axis=1)
    assert plan.shape == (32, 2) and np.isfinite(plan).all() and np.all(steps <= 0.045 + 1e-9)


class IntoTheWall:
    """Plans straight ahead along the estimated yaw (towards a wall sooner or later)."""

    context_size, uses_images = 0, False

    def __init__(self):
        self.calls, self.episodes = 0, 0

    def plan(self, observations):
        self.calls += 1
        self.episodes += sum(o.new_episode for o in observations)
        return [o.position + 0.045 * np.arange(1, 33)[:, None] * [math.cos(o.yaw), math.sin(o.yaw)]
                for o in observations]

    def forget(self, key):
        pass


def test_contact_collisions_in_the_scene_end_blocked_episodes(empty_scene):
    scenes, episodes = empty_scene
    protocol = RolloutProtocol(max_turns=0)  # the first contact ends the episode
    for r in run_episodes(IntoTheWall(), GroundTruthPose(), episodes, scenes, protocol, CAMERA, batch_size=4):
        assert r.end_reason == "blocked" and r.collisions == 1 and r.states[-1, 4] == 1
        # it stopped touching distance (0.18 m) from the geometry, up to a sub-step and the 1 cm raster
        trav, frame = scenes["E_0"].trav_map, scenes["E_0"].frame
        rows, cols = frame.world_to_index(r.states[-1, :2])
        assert free_space(trav, 0.16, 0.01)[rows, cols] and not free_space(trav, 0.21, 0.01)[rows, cols]


def test_agent_body_contacts_ignore_the_floor(empty_scene):
    scenes, _ = empty_scene
    scene = scenes["E_0"].scene
    room = scene.layout.rooms[0].rect
    with SimWorld(CAMERA) as world:
        world.load_scene(scene)
        body = AgentBody(world, lift=0.0)  # standing on the floor
        cx, cy = room.center
        assert not body.collides(cx, cy)
        wall_face = room.x0 + 0.06  # rooms own half of the 0.12 m wall
        assert body.collides(wall_face + 0.17, cy) and not body.collides(wall_face + 0.19, cy)


@pytest.mark.parametrize("protocol", [RolloutProtocol(max_stalled_plans=4),
                                      RolloutProtocol(**{**OFFICIAL, "max_replans": 12})], ids=["paper", "official"])
def test_same_seed_same_results_whatever_the_batch(furnished_scene, protocol):
    scenes, episodes = furnished_scene
    runs = [run_episodes(LocAStarAgent(), NoisyPose(0.1, 0.05, seed=3), episodes, scenes, protocol, CAMERA,
                         batch_size=b, seed=5) for b in (1, 4, 4)]
    assert any(r.collisions for r in runs[0])  # the contact checks were exercised
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            assert a.end_reason == b.end_reason and np.array_equal(a.states, b.states)
    changed = run_episodes(LocAStarAgent(), NoisyPose(0.1, 0.05, seed=4), episodes, scenes, protocol, CAMERA,
                           batch_size=4, seed=5)
    assert any(not np.array_equal(a.states, b.states) for a, b in zip(runs[0], changed))


def test_evaluate_writes_results_resumes_and_recomputes(empty_scene, furnished_scene, tmp_path):
    scenes = {**empty_scene[0], **furnished_scene[0]}
    episodes = empty_scene[1][:2] + furnished_scene[1][:2]
    protocol = RolloutProtocol(max_stalled_plans=3)
    metrics = evaluate_episodes(LocAStarAgent(), GroundTruthPose(), episodes[:3], scenes, protocol, tmp_path,
                                CAMERA, method="loc_astar_gt", batch_size=2, plots=2)
    assert metrics["episodes"] == 3 and (tmp_path / "plots" / "episodes.png").is_file()
    agent = IntoTheWall()  # resumed: only the missing episode runs
    metrics = evaluate_episodes(agent, GroundTruthPose(), episodes, scenes, protocol, tmp_path, CAMERA,
                                method="loc_astar_gt", plots=0)
    assert metrics["episodes"] == 4 and agent.episodes == 1 and len(completed_episodes(tmp_path)) == 4
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert set(on_disk["sr"]) == {"0.25", "0.3", "0.35"} and set(on_disk["sr"]["0.3"]) == {"0", "1", "10", "30", "50", "inf"}
    rows = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    reached = sum(r["end_reason"] == "reached" for r in rows)
    assert reached >= 2 and on_disk["sr"]["0.25"]["inf"] == pytest.approx(100 * reached / 4)
    assert recompute_metrics(tmp_path) == on_disk
    traj = np.loadtxt(tmp_path / "trajectories" / f"{rows[0]['scene']}_traj_{rows[0]['traj']}.txt")
    assert traj.shape[1] == 5 and int(traj[:, 4].sum()) == rows[0]["collisions"]
    assert "| tau_c |" in (tmp_path / "metrics.md").read_text()
    assert scalars(on_disk)["rollout/sr/tau_d=0.25/tau_c=inf"] == on_disk["sr"]["0.25"]["inf"]
    with pytest.raises(ValueError, match="stop_distance"):
        evaluate_episodes(agent, GroundTruthPose(), episodes, scenes, RolloutProtocol(stop_distance=0.3), tmp_path,
                          CAMERA)


class StraightPolicy(torch.nn.Module):
    """Stands in for FloDiffPolicy: waypoints straight ahead (robot frame, or world along the batch's yaw)."""

    def __init__(self):
        super().__init__()
        self.scale = torch.nn.Parameter(torch.tensor(0.045))
        self.seen = []

    plan_token_source = "plan"

    def encode_frames(self, frames):  # (N, 3, S, S) -> (N, 3) stand-in tokens
        return frames.mean(dim=(2, 3))

    def encode_floor_plan(self, floor_plan):
        return floor_plan.mean(dim=(2, 3))

    def predict_action_chunk(self, batch, num_samples=1, generator=None, frame="world"):
        self.seen.append((self.training, num_samples, {k: tuple(v.shape) for k, v in batch.items()}))
        steps = self.scale * torch.arange(1, 33, dtype=torch.float32)
        if frame == "robot":
            return torch.stack([steps, torch.zeros_like(steps)], -1).expand(len(batch["yaw"]), 32, 2)
        direction = torch.stack([torch.cos(batch["yaw"]), torch.sin(batch["yaw"])], -1)
        return batch["position"][:, None] + steps[None, :, None] * direction[:, None]


def test_flodiff_agent_builds_the_batch_contract(empty_scene):
    scenes, episodes = empty_scene
    policy = StraightPolicy().train()
    agent = FloDiffAgent(policy, context_size=3, image_size=32, num_samples=4, policy_batch_size=2)
    protocol = RolloutProtocol(max_replans=2, max_turns=1)
    results = run_episodes(agent, GroundTruthPose(), episodes[:2], scenes, protocol, CAMERA, batch_size=2)
    training, num_samples, shapes = policy.seen[0]
    assert not training and num_samples == 4 and policy.training  # eval inside, mode restored
    assert shapes == {"obs_tokens": (2, 4, 3), "plan_token": (2, 3), "position": (2, 2),
                      "yaw": (2,), "heading_point": (2, 2), "goal": (2, 2)}
    assert not agent._tokens  # forgotten at the end of each episode
    for r in results:  # straight ahead from the start heading, 16 waypoints of 0.045 m per plan
        assert r.end_reason in ("blocked", "replan_limit") and r.path_length > 0.1
        free = r.states[r.states[:, 4] == 0]
        heading = np.arctan2(free[1, 1] - free[0, 1], free[1, 0] - free[0, 0])
        assert heading == pytest.approx(r.spec.start[2], abs=1e-6)


@pytest.mark.parametrize("plan_input", ["plan", "rgb_and_plan"])
def test_flodiff_agent_tokens_follow_the_context_window(empty_scene, plan_input):
    """Over re-plans with 0, 1 and 3 new past frames (two episodes, one starting late), the agent's cached
    tokens give the plans of the images of the same context windows, oldest repeated at the start."""
    scenes, episodes = empty_scene
    a = scenes["E_0"]
    policy = tiny_policy("loc", floor_plan_input=plan_input)
    agent = FloDiffAgent(policy, context_size=3, image_size=32, num_samples=2, policy_batch_size=8)
    rng = np.random.default_rng(0)
    history = {0: [], 1: []}  # every frame of the episode so far

    def observe(key, new_episode, recent):
        images = [rng.integers(0, 256, (32, 32, 3), dtype=np.uint8) for _ in range(recent + 1)]
        history[key] += images
        x, y, yaw = episodes[key].start
        return Observation(key, new_episode, "E_0", a.floor_plan, a.frame, images[-1], images[:-1],
                           np.array([x, y]), yaw, np.array(episodes[key].goal), seed=100 * key + len(history[key]))

    for round_ in [[(0, True, 0)], [(0, False, 1), (1, True, 0)], [(0, False, 3), (1, False, 1)]]:
        observations = [observe(*o) for o in round_]
        plans = agent.plan(observations)
        for obs, plan in zip(observations, plans):
            window = [agent.inputs.frame(i) for i in history[obs.key][-4:]]
            frames = np.stack([window[0]] * (4 - len(window)) + window)
            inputs = agent.inputs(obs.scene, obs.floor_plan, obs.map_frame, frames, obs.position, obs.yaw, obs.goal)
            batch = {k: torch.from_numpy(np.asarray(v))[None] for k, v in inputs.items()}
            expected = policy.predict_action_chunk(batch, num_samples=2, generator=[torch.Generator().manual_seed(
                obs.seed)])
            np.testing.assert_allclose(plan, expected[0].double().numpy(), rtol=0, atol=1e-5)
    assert len(agent._tokens[0]) == 4 and len(agent._tokens[1]) == 3
    assert len(agent._plan_tokens) == (1 if plan_input == "plan" else 0)


def test_the_collision_body_never_shows_in_the_frames(empty_scene):
    scenes, episodes = empty_scene
    x, y, yaw = episodes[0].start
    with SimWorld(CAMERA) as world:
        world.load_scene(scenes["E_0"].scene)
        alone = world.render(x, y, yaw)
        body = AgentBody(world)
        for ahead in (0.5, 1.0):  # checked in front of the camera (another episode's position, say)
            body.collides(x + ahead * math.cos(yaw), y + ahead * math.sin(yaw))
            assert np.array_equal(world.render(x, y, yaw), alone)


def test_seeds_depend_on_the_episode_stream_and_plan_alone():
    a, b = EpisodeSpec("S", 0, (0.0, 0.0, 0.0), (1.0, 0.0), 1.0), EpisodeSpec("S", 1, (0.0, 0.0, 0.0), (1.0, 0.0), 1.0)
    assert episode_seed(3, a, "turns") == episode_seed(3, EpisodeSpec("S", 0, (5.0, 5.0, 1.0), (2.0, 2.0), 3.0),
                                                        "turns")
    assert len({str(episode_seed(s, e, stream)) for s in (3, 4) for e in (a, b) for stream in ("turns", "pose")}) == 8
    seeds = {plan_seed(s, e, k) for s in (3, 4) for e in (a, b) for k in range(3)}
    assert len(seeds) == 12 and all(0 <= v < 2 ** 64 for v in seeds) and plan_seed(3, a, 1) == plan_seed(3, a, 1)


def test_flodiff_trajectories_do_not_depend_on_the_batch(furnished_scene):
    """The same episodes, batched differently or a part of them alone (a resumed run), give bitwise the same
    trajectories; random turns, pose noise and diffusion noise are all drawn per episode."""
    scenes, episodes = furnished_scene
    protocol = RolloutProtocol(turn_direction="random", max_replans=6)  # contact checks, random turns
    policy = tiny_policy("loc")

    def run(episodes, batch_size, seed=0):
        agent = FloDiffAgent(policy, context_size=3, image_size=32, num_samples=2, policy_batch_size=8)
        return [r.states for r in run_episodes(agent, NoisyPose(0.1, 0.05, seed=seed), episodes, scenes, protocol,
                                               CAMERA, batch_size=batch_size, seed=seed)]

    together = run(episodes, 4)
    assert sum(int(s[:, 4].sum()) for s in together) > 0  # recovery turns were drawn
    for states in (run(episodes, 1), run(episodes[1:], 3)):
        assert all(np.array_equal(a, b) for a, b in zip(together[-len(states):], states))
    assert not any(np.array_equal(a, b) for a, b in zip(together, run(episodes, 4, seed=1)))


def test_configs_build_protocols_and_pose_sources():
    paper = to_dataclass(RolloutProtocol, compose("generate", ["+rollout=paper"]).rollout, "rollout")
    official = to_dataclass(RolloutProtocol, compose("generate", ["+rollout=official"]).rollout, "rollout")
    assert paper == RolloutProtocol()
    assert official == RolloutProtocol(**OFFICIAL)
    noisy = make_pose_source(compose("generate", ["+pose=noisy", "pose.noise_std=0.3"]).pose)
    assert isinstance(noisy, NoisyPose) and noisy.noise_std == 0.3
    assert isinstance(make_pose_source({"name": "gt"}), GroundTruthPose)
    with pytest.raises(ValueError, match="unknown key"):
        make_pose_source({"name": "noisy", "sigma": 1.0})
    with pytest.raises(ValueError, match="turn_direction"):
        RolloutProtocol(turn_direction="left")
    with pytest.raises(ValueError, match="max_stalled_plans"):
        RolloutProtocol(max_replans=None, max_stalled_plans=None)


@pytest.mark.slow
def test_worker_processes_give_the_same_results(furnished_scene):
    scenes, episodes = furnished_scene
    protocol = RolloutProtocol(max_replans=10)
    local, spawned = (run_episodes(LocAStarAgent(), NoisyPose(0.05, seed=1), episodes, scenes, protocol, CAMERA,
                                   batch_size=4, workers=w) for w in (0, 2))
    for a, b in zip(local, spawned):
        assert a.end_reason == b.end_reason and np.array_equal(a.states, b.states)
