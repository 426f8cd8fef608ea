import numpy as np
import pytest

from flona.data.episodes import (EpisodeConfig, ExpertPlanner, heading_points, sample_episode, sample_recovery,
                                 sample_route_recovery)
from flona.planning.grid import free_space
from flona.scenes import generate_scene, map_frame_for, traversability_map


@pytest.fixture(scope="module")
def scene_maps(layout_cfg, furniture_cfg):
    scene = generate_scene("T_0", "medium", 3, layout_cfg, furniture_cfg)
    frame = map_frame_for(scene)
    return frame, traversability_map(scene, frame)


def test_episodes_collision_free_spaced_and_headed(scene_maps):
    frame, trav = scene_maps
    cfg = EpisodeConfig()
    planner = ExpertPlanner(trav, frame, cfg)
    dilated = free_space(trav, cfg.robot_radius, frame.resolution)
    rng = np.random.default_rng(0)
    for _ in range(8):
        ep = sample_episode(rng, planner)
        pos = ep.positions
        assert np.linalg.norm(ep.start - ep.goal) >= cfg.min_start_goal_distance
        # every frame, and the straight steps between them, on the map dilated by the robot radius
        dense = np.concatenate([pos[:-1] + t * np.diff(pos, axis=0) for t in np.linspace(0, 1, 5)])
        rows, cols = frame.world_to_index(dense)
        assert dilated[rows, cols].all()
        steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        assert np.all(steps <= cfg.frame_spacing + 1e-9)
        assert np.median(steps) == pytest.approx(cfg.frame_spacing, abs=1e-6)
        assert steps.sum() >= np.linalg.norm(ep.goal - ep.start) - 1e-6
        # r_i = p_{i+6} - p_i
        k = cfg.heading_offset
        assert np.allclose(ep.heading_points[:-k], pos[k:])
        assert ep.as_array().shape == (len(pos), 4)


def test_heading_continues_past_the_end():
    pos = np.stack([np.arange(10) * 0.045, np.zeros(10)], -1)
    ahead = heading_points(pos, 6)
    assert np.allclose(ahead[:4], pos[6:])
    assert np.allclose(ahead[-1], [pos[-1, 0] + 6 * 0.045, 0.0])
    assert (np.diff(ahead[:, 0]) > 0).all()  # yaw stays defined (never a zero vector)


def test_unreachable_distance_raises(scene_maps):
    frame, trav = scene_maps
    cfg = EpisodeConfig(min_start_goal_distance=100.0, max_tries=5)
    with pytest.raises(RuntimeError, match="min_start_goal_distance"):
        sample_episode(np.random.default_rng(0), ExpertPlanner(trav, frame, cfg))


def _clearance(trav, frame, points):
    """Metres from each point to the nearest obstacle pixel."""
    import cv2

    dist = cv2.distanceTransform((trav > 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    rows, cols = frame.world_to_index(points)
    return dist[rows, cols] * frame.resolution


def test_clearance_keeps_paths_off_obstacles(scene_maps):
    frame, trav = scene_maps
    plain, roomy = EpisodeConfig(), EpisodeConfig(clearance=0.15)
    gaps = []
    for cfg in (plain, roomy):
        rng = np.random.default_rng(3)
        planner = ExpertPlanner(trav, frame, cfg)
        eps = [sample_episode(rng, planner) for _ in range(6)]
        gap = np.concatenate([_clearance(trav, frame, e.positions) for e in eps])
        assert gap.min() >= cfg.robot_radius - 0.02  # still on the dilated map
        gaps.append(gap)
    # the plain paths graze obstacles (radius + 7 cm); with clearance almost no point comes that close
    assert np.mean(gaps[0] < 0.25) > 0.1
    assert np.mean(gaps[1] < 0.25) < 0.02


def test_recovery_episode_starts_off_path_and_follows_the_expert_planner(scene_maps):
    frame, trav = scene_maps
    cfg = EpisodeConfig(clearance=0.1, recovery_per_episode=1, recovery_offset=0.3, recovery_yaw=90.0,
                        recovery_frames=40)
    planner = ExpertPlanner(trav, frame, cfg)
    rng = np.random.default_rng(5)
    expert = sample_episode(rng, planner)
    turned = 0
    for _ in range(6):
        drawn = sample_recovery(rng, planner, expert)
        assert drawn is not None
        rec, whole = drawn
        assert 2 <= len(rec.positions) <= min(cfg.recovery_frames, whole)
        start = rec.positions[0]
        assert np.linalg.norm(expert.positions - start, axis=1).min() <= cfg.recovery_offset + 1e-6
        assert planner.grid.is_free(start)
        # the label of the off-path pose is the expert planner's path from it to the episode's goal
        from flona.planning.paths import resample

        path = resample(planner.path(start, expert.goal), cfg.frame_spacing)
        assert np.allclose(rec.positions, path[:len(rec.positions)]) and whole == len(path)
        # the first frame looks along the drawn heading, off the path by at most recovery_yaw
        traj = rec.as_array()
        yaw0 = np.arctan2(traj[0, 3] - traj[0, 1], traj[0, 2] - traj[0, 0])
        path_yaw = rec.yaws[1]
        off = abs(np.degrees(np.angle(np.exp(1j * (yaw0 - path_yaw)))))
        assert off <= cfg.recovery_yaw + 25  # the path's own bend over the first frames adds a little
        turned += off > 20
    assert turned >= 2


def test_route_recovery_starts_on_the_floor_plan_route_before_the_furniture_that_blocks_it():
    """A 6 m x 3 m room (2 cm/px) with a 0.8 m box in its middle that only the traversability map shows:
    the floor-plan route runs straight through the box, the expert goes around it."""
    from flona.map_frame import MapFrame
    from flona.planning.paths import resample
    from flona.planning.route import RouteGrid

    frame = MapFrame(150, 300, 0.02)
    plan = np.full((150, 300), 255, np.uint8)
    plan[:5], plan[-5:], plan[:, :5], plan[:, -5:] = 0, 0, 0, 0
    trav = plan.copy()
    trav[55:95, 130:170] = 0  # the box: x, y in [-0.4, 0.4] m
    cfg = EpisodeConfig(clearance=0.1, route_recovery_per_episode=1, route_recovery_look=0.6, recovery_yaw=60.0)
    planner = ExpertPlanner(trav, frame, cfg)
    floor = RouteGrid(plan, frame, cfg.robot_radius, cfg.planning_cell, cfg.clearance)
    expert = planner.episode(np.array([-2.5, 0.0]), np.array([2.5, 0.0]))
    assert expert is not None and np.abs(expert.positions[:, 1]).max() > 0.5  # around the box
    rng = np.random.default_rng(0)
    for _ in range(5):
        rec, whole = sample_route_recovery(rng, planner, expert, floor)
        start = rec.positions[0]
        # on the floor-plan route (y = 0), free, and at most look + robot radius before the box (x = -0.4)
        assert abs(start[1]) < 0.03 and planner.grid.is_free(start)
        assert -0.4 - cfg.robot_radius - cfg.route_recovery_look - 0.05 <= start[0] < -0.4 - cfg.robot_radius
        path = resample(planner.path(start, expert.goal), cfg.frame_spacing)  # labelled by the expert planner
        assert np.allclose(rec.positions, path[:len(rec.positions)]) and whole == len(path)
        assert abs(np.degrees(rec.start_yaw)) <= cfg.recovery_yaw / 2 + 1e-6


def test_bad_recovery_and_clearance_values_name_the_key():
    with pytest.raises(ValueError, match="clearance"):
        EpisodeConfig(clearance=-0.1)
    with pytest.raises(ValueError, match="recovery"):
        EpisodeConfig(recovery_yaw=270.0)
    with pytest.raises(ValueError, match="recovery_frames"):
        EpisodeConfig(recovery_frames=1)
    with pytest.raises(ValueError, match="route_recovery_look"):
        EpisodeConfig(route_recovery_look=0.0)
