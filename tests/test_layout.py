import numpy as np
import pytest

from flona.planning.grid import free_space
from flona.scenes import SIZE_CLASSES, floor_plan, generate_scene, map_frame_for, traversability_map
from flona.scenes.layout import generate_layout

AREA_LIMITS = {"small": (0, 20), "medium": (20, 80), "large": (80, 1e9)}


@pytest.mark.parametrize("size_class", SIZE_CLASSES)
def test_layouts_connected_with_wide_doors(size_class, layout_cfg):
    for seed in range(15):
        layout = generate_layout(np.random.default_rng(seed), size_class, layout_cfg)
        lo, hi = AREA_LIMITS[size_class]
        assert lo <= layout.footprint.area <= hi
        assert layout.reachable_rooms(0) == set(range(len(layout.rooms)))
        assert all(d.width >= 0.8 for d in layout.doors)
        assert sum(r.rect.area for r in layout.rooms) == pytest.approx(layout.footprint.area)


def test_large_scenes_have_corridor_and_several_rooms(layout_cfg):
    layouts = [generate_layout(np.random.default_rng(s), "large", layout_cfg) for s in range(10)]
    assert all(len(l.rooms) >= 4 for l in layouts)
    assert any(r.corridor for l in layouts for r in l.rooms)


def _room_pixels(scene, frame, mask):
    """Per room, whether any pixel of ``mask`` lies inside it."""
    found = []
    for room in scene.layout.rooms:
        r = room.rect
        (c0, r0), (c1, r1) = frame.world_to_pixel(np.array([[r.x0, r.y0], [r.x1, r.y1]])).astype(int)
        found.append(mask[r0:r1, c0:c1].any())
    return found


@pytest.mark.parametrize("size_class", SIZE_CLASSES)
def test_every_room_reachable_by_the_robot(size_class, layout_cfg, furniture_cfg):
    """On the geometry itself: the robot's free space (furniture included) is one region touching every room."""
    import cv2

    for seed in range(4):
        scene = generate_scene("T_0", size_class, seed, layout_cfg, furniture_cfg)
        frame = map_frame_for(scene)
        free = free_space(traversability_map(scene, frame), 0.18, frame.resolution)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=8)
        big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] * frame.resolution**2 > 0.2]
        assert len(big) == 1, f"seed {seed}: free space splits into {len(big)} regions"
        assert all(_room_pixels(scene, frame, labels == big[0]))


def test_door_openings_are_gaps_in_the_floor_plan(layout_cfg, furniture_cfg):
    scene = generate_scene("T_0", "large", 1, layout_cfg, furniture_cfg)
    frame = map_frame_for(scene)
    plan = floor_plan(scene, frame)
    for door in scene.layout.doors:
        a, b = door.span
        along = np.linspace(a + 0.02, b - 0.02, 20)
        pts = np.stack([np.full_like(along, door.coord), along] if door.vertical else [along, np.full_like(along, door.coord)], -1)
        rows, cols = frame.world_to_index(pts)
        assert (plan[rows, cols] == 255).all()
        # and the wall itself is drawn just beyond the opening
        beyond = np.array([door.coord, b + 0.05] if door.vertical else [b + 0.05, door.coord])
        r, c = frame.world_to_index(beyond)
        assert plan[r, c] == 0
