import numpy as np
import pytest

from flona.scenes import Box, Part, floor_plan, generate_scene, map_frame_for, traversability_map


@pytest.fixture(scope="module")
def furnished(layout_cfg, furniture_cfg):
    scene = generate_scene("T_0", "large", 7, layout_cfg, furniture_cfg)
    frame = map_frame_for(scene)
    return scene, frame, floor_plan(scene, frame), traversability_map(scene, frame)


def _box_pixels(frame, box: Box, shrink=0.02):
    (cx, cy, _), (sx, sy, _) = box.center, box.size
    xs = np.linspace(cx - sx / 2 + shrink, cx + sx / 2 - shrink, 5)
    ys = np.linspace(cy - sy / 2 + shrink, cy + sy / 2 - shrink, 5)
    return frame.world_to_index(np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2))


def test_furniture_on_traversability_map_but_not_on_floor_plan(furnished):
    scene, frame, plan, trav = furnished
    furniture = scene.parts_of("furniture")
    assert len(furniture) >= 5
    for part in furniture:
        in_band = [b for b in part.boxes if b.center[2] + b.size[2] / 2 > 0.15]
        for box in in_band:
            rows, cols = _box_pixels(frame, box)
            assert (trav[rows, cols] == 0).all(), f"{part.name} missing from the traversability map"
            assert (plan[rows, cols] == 255).all(), f"{part.name} drawn on the floor plan"


def test_walls_on_both_maps(furnished):
    scene, frame, plan, trav = furnished
    for part in scene.parts_of("wall"):
        for box in part.boxes:
            if box.center[2] - box.size[2] / 2 > 1.7:  # lintels above doors are above the band
                continue
            rows, cols = _box_pixels(frame, box, shrink=0.01)
            assert (plan[rows, cols] == 0).all() and (trav[rows, cols] == 0).all()


def test_obstacle_band_limits(layout_cfg, furniture_cfg):
    """Geometry entirely below 0.15 m or above 1.70 m is not an obstacle; a table top at 0.75 m is."""
    scene = generate_scene("T_0", "small", 0, layout_cfg, furniture_cfg)
    scene.parts = [p for p in scene.parts if p.kind != "furniture"]
    cx, cy = scene.layout.rooms[0].rect.center
    low = Box((cx - 0.6, cy, 0.05), (0.3, 0.3, 0.1))  # a rug-height box
    high = Box((cx, cy, 1.9), (0.3, 0.3, 0.2))  # a lamp hanging above the band
    top = Box((cx + 0.6, cy, 0.75), (0.3, 0.3, 0.04))  # a floating table top
    scene.parts += [Part(n, "furniture", (1, 0, 0, 1), [b]) for n, b in (("low", low), ("high", high), ("top", top))]
    frame = map_frame_for(scene)
    trav = traversability_map(scene, frame)
    value = lambda b: trav[frame.world_to_index(np.array(b.center[:2]))]
    assert value(low) == 255 and value(high) == 255 and value(top) == 0


def test_outside_the_building_is_not_traversable(furnished):
    scene, frame, _, trav = furnished
    f = scene.layout.footprint
    r, c = frame.world_to_index(np.array([f.x1 + 0.3, 0.0]))
    assert trav[r, c] == 0
