import numpy as np

from flona.map_frame import MapFrame


def test_official_convention():
    frame = MapFrame(height=400, width=600, resolution=0.01)
    colrow = frame.world_to_pixel(np.array([1.0, -0.5]))
    assert np.allclose(colrow, [1.0 / 0.01 + 300, -0.5 / 0.01 + 200])  # col = x / res + W / 2


def test_round_trip_and_index():
    frame = MapFrame(300, 300, 0.02)
    xy = np.random.default_rng(0).uniform(-2.9, 2.9, size=(50, 2))
    assert np.allclose(frame.pixel_to_world(frame.world_to_pixel(xy)), xy)
    rows, cols = frame.world_to_index(xy)
    centres = frame.index_to_world(rows, cols)
    assert np.abs(centres - xy).max() <= 0.01 + 1e-9  # within half a pixel
    assert frame.contains(xy).all()
    assert not frame.contains(np.array([3.1, 0.0]))
