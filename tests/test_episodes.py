import numpy as np
import pytest

from flona.data.episodes import EpisodeConfig, heading_points, planning_grid, sample_episode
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
    grid = planning_grid(trav, frame, cfg)
    dilated = free_space(trav, cfg.robot_radius, frame.resolution)
    rng = np.random.default_rng(0)
    for _ in range(8):
        ep = sample_episode(rng, grid, cfg)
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
        sample_episode(np.random.default_rng(0), planning_grid(trav, frame, cfg), cfg)
