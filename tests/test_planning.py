import numpy as np
import pytest
from scipy import ndimage

from flona.map_frame import MapFrame
from flona.planning.astar import astar
from flona.planning.grid import GridRegions, PlanningGrid, free_space
from flona.planning.paths import geodesic_length, path_length, plan_path, resample, shortcut
from flona.planning.route import RouteGrid


def _length(cells):
    return float(np.linalg.norm(np.diff(cells, axis=0), axis=1).sum())


def test_astar_straight_and_around_a_wall():
    free = np.ones((20, 20), bool)
    assert _length(astar(free, (0, 0), (0, 19))) == pytest.approx(19)
    assert _length(astar(free, (0, 0), (19, 19))) == pytest.approx(19 * np.sqrt(2))
    free[:, 10] = False
    free[19, 10] = True  # one gap at the bottom
    path = astar(free, (0, 0), (0, 19))
    assert all(free[r, c] for r, c in path)
    # diagonally down to (19, 9), straight through the gap to (19, 11) (no corner cutting), up to (0, 19)
    assert _length(path) == pytest.approx((9 * np.sqrt(2) + 10) + 2 + (8 * np.sqrt(2) + 11))


def _dijkstra_length(free, start, goal):
    """Reference: plain Dijkstra with the same moves (8-connected, no corner cutting)."""
    import heapq

    h, w = free.shape
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == goal:
            return d
        if d > dist[(r, c)]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if (dr or dc) and 0 <= nr < h and 0 <= nc < w and free[nr, nc]:
                    if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                        continue
                    nd = d + (np.sqrt(2) if dr and dc else 1.0)
                    if nd < dist.get((nr, nc), np.inf):
                        dist[(nr, nc)] = nd
                        heapq.heappush(heap, (nd, (nr, nc)))
    return None


def test_astar_is_optimal_on_random_grids():
    rng = np.random.default_rng(0)
    for _ in range(30):
        free = rng.random((25, 25)) > 0.3
        cells = np.argwhere(free)
        a, b = (tuple(int(v) for v in cells[i]) for i in rng.choice(len(cells), 2, replace=False))
        path, ref = astar(free, a, b), _dijkstra_length(free, a, b)
        if ref is None:
            assert path is None
        else:
            assert _length(path) == pytest.approx(ref)
            assert tuple(path[0]) == a and tuple(path[-1]) == b


def test_astar_no_path_and_bad_endpoints():
    free = np.ones((10, 10), bool)
    free[:, 5] = False
    assert astar(free, (0, 0), (0, 9)) is None
    with pytest.raises(ValueError, match="not a free cell"):
        astar(free, (0, 5), (0, 9))
    with pytest.raises(ValueError, match="start"):
        astar(free, (-1, 0), (0, 9))


def test_astar_does_not_cut_corners():
    free = np.ones((3, 3), bool)
    free[0, 1] = free[1, 0] = False
    assert astar(free, (0, 0), (1, 1)) is None  # the diagonal squeezes between two obstacles


def test_resample_spacing_and_ends():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    out = resample(pts, 0.045)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert np.allclose(out[0], pts[0]) and np.allclose(out[-1], pts[-1])
    # every step is 0.045 m of path; only the step that cuts the corner is a shorter chord
    assert (np.abs(steps[:-1] - 0.045) > 1e-9).sum() == 1
    assert steps.min() >= 0.045 / np.sqrt(2) - 1e-9 or steps.argmin() == len(steps) - 1
    assert 0 < steps[-1] <= 0.045 + 1e-9


def test_plan_path_stays_free_and_is_shortcut():
    frame = MapFrame(400, 400, 0.01)
    occ = np.full((400, 400), 255, np.uint8)
    occ[:, 195:205] = 0
    occ[300:, 195:205] = 255  # a door at the bottom
    grid = PlanningGrid.from_free_space(free_space(occ, 0.18, 0.01), frame, 0.05)
    start, goal = np.array([-1.0, -1.0]), np.array([1.0, -1.0])
    path = plan_path(grid, start, goal)
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    dense = resample(path, 0.01)
    assert grid.is_free(dense).all()
    assert len(path) <= 4  # straight segments to the door corners and on
    assert path_length(path) < path_length(plan_path(grid, start, goal, smooth=False))


def _segment_is_free(grid, a, b):
    """The reference line check: np.linspace points every half pixel, one segment at a time."""
    n = int(np.ceil(np.linalg.norm(b - a) / (0.5 * grid.frame.resolution))) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    return bool(grid.is_free(a * (1 - t) + b * t).all())


def _farthest_visible(grid, points):
    """The reference string pulling: from each kept point, the last later point it sees, tried one by one."""
    kept, i = [points[0]], 0
    while i < len(points) - 1:
        j = len(points) - 1
        while j > i + 1 and not _segment_is_free(grid, points[i], points[j]):
            j -= 1
        kept.append(points[j])
        i = j
    return np.array(kept)


def test_shortcut_and_line_checks_match_one_segment_at_a_time():
    rng = np.random.default_rng(3)
    frame = MapFrame(300, 300, 0.01)
    occ = np.full((300, 300), 255, np.uint8)
    for r, c in rng.integers(20, 260, size=(14, 2)):
        occ[r:r + 25, c:c + 25] = 0  # boxes
    grid = PlanningGrid.from_free_space(free_space(occ, 0.05, 0.01), frame, 0.05)
    a = np.array([-1.2, -1.2])
    ends = rng.uniform(-1.4, 1.4, size=(40, 2))
    ends[0] = a  # a zero-length segment
    checked = grid.lines_are_free(a, ends)
    assert checked.tolist() == [_segment_is_free(grid, a, e) for e in ends]
    assert 0 < checked.sum() < len(ends)
    compared = 0
    while compared < 6:
        s, g = rng.uniform(-1.4, 1.4, size=(2, 2))
        cells = plan_path(grid, s, g, smooth=False) if grid.free[grid.to_cell(s)] and grid.free[grid.to_cell(g)] else None
        if cells is not None:
            assert np.array_equal(shortcut(grid, cells, block=4), _farthest_visible(grid, cells))
            assert np.array_equal(shortcut(grid, cells), _farthest_visible(grid, cells))
            compared += 1


def test_route_grid_avoiding_goes_round_a_bump_where_there_is_room():
    frame = MapFrame(300, 300, 0.01)
    occ = np.full((300, 300), 255, np.uint8)
    occ[[0, -1], :] = 0
    occ[:, [0, -1]] = 0
    grid = RouteGrid(occ, frame, radius=0.18, cell=0.05)
    start, goal = np.array([-1.0, 0.0]), np.array([1.0, 0.0])
    straight = grid.route(start, goal)
    assert np.abs(straight[:, 1]).max() < 0.05
    bumped = grid.avoiding(np.array([[0.0, 0.0]]), radius=0.3, weight=50.0)
    around = bumped.route(start, goal)
    assert np.linalg.norm(around[:, None] - np.array([0.0, 0.0]), axis=-1).min() >= 0.25
    assert np.array_equal(grid.route(start, goal), straight)  # the scene's own grid is unchanged
    assert (grid.avoiding(np.zeros((0, 2)), 0.3, 50.0).graph != grid.graph).nnz == 0


def test_grid_regions_give_the_nearest_cell_of_the_asked_region():
    fine = np.ones((100, 100), bool)
    fine[:, 48:52] = False  # two rooms; coarse columns 9 and 10 (5 px each) touch the wall
    grid = PlanningGrid.from_free_space(fine, MapFrame(100, 100, 0.01), 0.05)
    labels = ndimage.label(grid.free)[0]
    regions = GridRegions(grid, labels)
    left, right = labels[10, 0], labels[10, 19]
    assert left and right and left != right
    wall = grid.cell_centers([[10, 9]])[0]
    assert regions.cell(wall) == (10, 9)
    assert regions.nearest(wall, right) == (10, 11) and regions.nearest(wall, left) == (10, 8)
    assert regions.nearest(wall) == (10, 8)  # any region: the closer one
    far = grid.cell_centers([[10, 19]])[0] + [5.0, 0.0]  # metres off the map: clipped to its edge first
    assert regions.cell(far) == (10, 19) and regions.nearest(far, left) == (10, 8)
    with pytest.raises(ValueError, match="shape"):
        GridRegions(grid, labels[:-1])
    with pytest.raises(ValueError, match="no free cell"):
        GridRegions(grid, np.zeros_like(labels)).nearest(wall, 3)


def test_geodesic_length_around_a_wall_tip_is_the_known_shortest_path():
    """A 4 m room with a 0.1 m wall from its top edge to the centre (x = 0, y in [-2, 0]), dilated by the robot
    radius 0.18 m: the shortest way from (-1, -1) to (1, -1) goes round the rounded tip, two tangents, two arcs of
    radius 0.18 about the wall's corners (+-0.05, 0) and the 0.1 m between them."""
    res, r = 0.01, 0.18
    room = np.full((400, 400), 255, np.uint8)
    room[:3], room[-3:], room[:, :3], room[:, -3:] = 0, 0, 0, 0
    room[:200, 195:205] = 0
    frame = MapFrame(400, 400, res)
    grid = PlanningGrid.from_free_space(free_space(room, r, res), frame, 0.05)
    c, s = np.array([-0.05, 0.0]), np.array([-1.0, -1.0])
    d = np.linalg.norm(s - c)
    tangent = np.sqrt(d ** 2 - r ** 2)
    side = (np.arctan2(*(s - c)[::-1]) - np.arccos(r / d)) % (2 * np.pi)  # the tangent point's angle about the corner
    arc = r * (side - np.pi / 2)  # from there round to the point below the corner (+y)
    expected = 2 * (tangent + arc) + 0.1
    assert expected == pytest.approx(3.174, abs=1e-3)
    length = geodesic_length(grid, s, np.array([1.0, -1.0]))
    assert expected - 0.005 <= length <= expected + 0.01  # about a pixel per corner (the 5 cm grid alone: +0.09)
    assert geodesic_length(grid, np.array([-1.0, 1.0]), np.array([1.0, 1.5])) == pytest.approx(np.hypot(2, 0.5))
    closed = room.copy()
    closed[:, 195:205] = 0
    shut = PlanningGrid.from_free_space(free_space(closed, r, res), frame, 0.05)
    assert geodesic_length(shut, s, np.array([1.0, -1.0])) == np.inf
