"""Furniture the floor plan does not show (boxes, cabinets, tables and chairs with legs) and wall decor.

Pieces are placed in rooms by rejection sampling on a 5 cm occupancy grid: away from door openings,
not overlapping each other, and only if the free space, shrunk by the robot radius, stays one
connected region (so furniture never closes a door or cuts a room off).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from flona.scenes.appearance import Palette
from flona.scenes.layout import Layout, LayoutConfig, Rect
from flona.scenes.scene import Box, Part

FURNITURE_KINDS = ("box", "cabinet", "table", "chair")
CELL = 0.05  # occupancy grid cell, metres


@dataclass(frozen=True)
class FurnitureConfig:
    per_m2: float = 0.12  # expected pieces per square metre of room (corridors get a third)
    kinds: dict | None = None  # kind -> relative frequency
    door_clearance: float = 0.9  # metres kept free in front of each door, both sides
    chairs_per_table: tuple[int, int] = (0, 4)
    decor_per_room: tuple[int, int] = (1, 3)
    robot_radius: float = 0.18  # free space must stay connected for a robot this wide
    attempts: int = 30

    def __post_init__(self):
        unknown = set(self.kinds or {}) - set(FURNITURE_KINDS)
        if unknown:
            raise ValueError(f"world.furniture.kinds has unknown kinds {sorted(unknown)}; known: {FURNITURE_KINDS}")


def _local_boxes(kind: str, rng: np.random.Generator) -> tuple[list[tuple], float, float]:
    """Boxes (lo, hi) of one piece in its own frame, footprint centred on 0, back side at +y."""
    if kind == "box":
        w, d, h = rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.9)
        return [((-w / 2, -d / 2, 0), (w / 2, d / 2, h))], w, d
    if kind == "cabinet":
        w, d, h = rng.uniform(0.6, 1.6), rng.uniform(0.35, 0.6), rng.uniform(0.8, 2.0)
        return [((-w / 2, -d / 2, 0), (w / 2, d / 2, h))], w, d
    if kind == "table":
        w, d, h, leg = rng.uniform(0.8, 1.6), rng.uniform(0.6, 1.0), rng.uniform(0.72, 0.78), 0.05
        boxes = [((-w / 2, -d / 2, h - 0.04), (w / 2, d / 2, h))]
        legs_x, legs_y = (-w / 2 + 0.03, w / 2 - 0.03 - leg), (-d / 2 + 0.03, d / 2 - 0.03 - leg)
        boxes += [((x, y, 0), (x + leg, y + leg, h - 0.04)) for x in legs_x for y in legs_y]
        return boxes, w, d
    if kind == "chair":
        s, seat, back, leg = rng.uniform(0.4, 0.5), 0.45, rng.uniform(0.85, 0.95), 0.035
        boxes = [((-s / 2, -s / 2, seat - 0.04), (s / 2, s / 2, seat)),
                 ((-s / 2, s / 2 - 0.04, seat), (s / 2, s / 2, back))]
        corners = (-s / 2, s / 2 - leg)
        boxes += [((x, y, 0), (x + leg, y + leg, seat - 0.04)) for x in corners for y in corners]
        return boxes, s, s
    raise ValueError(f"unknown furniture kind {kind!r}; known: {FURNITURE_KINDS}")


def _place(local: list[tuple], x: float, y: float, quarter_turns: int) -> list[Box]:
    """Local boxes rotated by ``quarter_turns`` x 90 deg and moved to (x, y)."""
    boxes = []
    for lo, hi in local:
        corners = np.array([[lo[0], lo[1]], [hi[0], hi[1]]])
        for _ in range(quarter_turns % 4):
            corners = corners @ np.array([[0, 1], [-1, 0]])  # (x, y) -> (-y, x)
        (x0, y0), (x1, y1) = corners.min(0), corners.max(0)
        boxes.append(Box.from_bounds((x0 + x, y0 + y, lo[2]), (x1 + x, y1 + y, hi[2])))
    return boxes


def _footprint(boxes: list[Box]) -> Rect:
    c, s = np.array([b.center for b in boxes]), np.array([b.size for b in boxes])
    lo, hi = (c - s / 2).min(0), (c + s / 2).max(0)
    return Rect(lo[0], lo[1], hi[0], hi[1])


class OccupancyGrid:
    """Coarse occupancy of the footprint used while placing furniture."""

    def __init__(self, footprint: Rect, walls: list[Box], robot_radius: float):
        self.origin = (footprint.x0 - 0.5, footprint.y0 - 0.5)
        self.shape = (int(np.ceil((footprint.height + 1) / CELL)), int(np.ceil((footprint.width + 1) / CELL)))
        self.blocked = np.ones(self.shape, np.uint8)
        self.forbidden = np.zeros(self.shape, np.uint8)  # no furniture here, but the robot may pass
        self.radius_cells = robot_radius / CELL
        self.fill(self.blocked, footprint, 0)
        for wall in walls:
            self.fill(self.blocked, _footprint([wall]), 1)

    def _slices(self, r: Rect):
        c0, c1 = int(np.floor((r.x0 - self.origin[0]) / CELL)), int(np.ceil((r.x1 - self.origin[0]) / CELL))
        r0, r1 = int(np.floor((r.y0 - self.origin[1]) / CELL)), int(np.ceil((r.y1 - self.origin[1]) / CELL))
        return slice(max(r0, 0), max(r1, 0)), slice(max(c0, 0), max(c1, 0))

    def fill(self, grid: np.ndarray, r: Rect, value: int):
        grid[self._slices(r)] = value

    def is_clear(self, r: Rect) -> bool:
        s = self._slices(r)
        return not self.blocked[s].any() and not self.forbidden[s].any()

    def stays_connected(self, r: Rect) -> bool:
        """Whether the robot's free space is still one region with ``r`` blocked."""
        blocked = self.blocked.copy()
        self.fill(blocked, r, 1)
        dist = cv2.distanceTransform((1 - blocked).astype(np.uint8), cv2.DIST_L2, 5)
        free = (dist > self.radius_cells).astype(np.uint8)
        n, _, stats, _ = cv2.connectedComponentsWithStats(free, connectivity=8)
        min_cells = 0.1 / CELL**2  # ignore pockets under 0.1 m^2 (no episode starts there)
        return int((stats[1:, cv2.CC_STAT_AREA] >= min_cells).sum()) <= 1


def _door_zones(layout: Layout, clearance: float) -> list[Rect]:
    zones = []
    for d in layout.doors:
        a, b = d.span[0] - 0.15, d.span[1] + 0.15
        lo, hi = d.coord - clearance, d.coord + clearance
        zones.append(Rect(lo, a, hi, b) if d.vertical else Rect(a, lo, b, hi))
    return zones


def furnish(rng: np.random.Generator, layout: Layout, walls: list[Part], palette: Palette,
            cfg: FurnitureConfig, layout_cfg: LayoutConfig) -> list[Part]:
    """Furniture and decor parts for every room of ``layout``."""
    # lintels over doors (starting at door height) do not block the floor
    standing = [b for p in walls for b in p.boxes if b.center[2] - b.size[2] / 2 < layout_cfg.door_height]
    grid = OccupancyGrid(layout.footprint, standing, cfg.robot_radius)
    for zone in _door_zones(layout, cfg.door_clearance):
        grid.fill(grid.forbidden, zone, 1)
    kinds = cfg.kinds or {k: 1.0 for k in FURNITURE_KINDS}
    names, weights = list(kinds), np.array(list(kinds.values()), float)
    half = layout_cfg.wall_thickness / 2
    parts: list[Part] = []

    def try_place(kind: str, room: Rect, local=None, spot=None) -> Rect | None:
        if local is None:
            local, w, d = _local_boxes(kind, rng)
        for _ in range(cfg.attempts if spot is None else 1):
            turns = int(rng.integers(4)) if spot is None else spot[2]
            if spot is not None:
                x, y = spot[0], spot[1]
            elif kind == "cabinet":  # cabinets stand with their back to a wall
                x, y, turns = _against_wall(rng, room, local, half)
            else:
                x, y = rng.uniform(room.x0, room.x1), rng.uniform(room.y0, room.y1)
            boxes = _place(local, x, y, turns)
            fp = _footprint(boxes)
            inner = room.inset(half + 0.02)
            if not (inner.x0 <= fp.x0 and fp.x1 <= inner.x1 and inner.y0 <= fp.y0 and fp.y1 <= inner.y1):
                continue
            if grid.is_clear(fp) and grid.stays_connected(fp):
                grid.fill(grid.blocked, fp, 1)
                parts.append(Part(f"{kind}_{len(parts)}", "furniture", palette.furniture(rng), boxes))
                return fp
        return None

    for room in layout.rooms:
        density = cfg.per_m2 * (1 / 3 if room.corridor else 1)
        for _ in range(rng.poisson(density * room.rect.area)):
            kind = names[rng.choice(len(names), p=weights / weights.sum())]
            fp = try_place(kind, room.rect)
            if kind == "table" and fp is not None:
                _seat_chairs(rng, fp, room.rect, cfg, try_place)
        parts += _decor(rng, layout, room.index, palette, cfg, layout_cfg)
    return parts


def _against_wall(rng, room: Rect, local, half: float) -> tuple[float, float, int]:
    """A position and turn putting a piece's back (+y side) against a random wall of ``room``."""
    lo, hi = local[0]  # the body box
    depth = hi[1] - lo[1]
    gap = half + 0.03 + depth / 2
    side = int(rng.integers(4))  # 0: back to +y wall, 1: to -x wall, 2: to -y wall, 3: to +x wall
    if side == 0:
        return rng.uniform(room.x0, room.x1), room.y1 - gap, 0
    if side == 1:
        return room.x0 + gap, rng.uniform(room.y0, room.y1), 1
    if side == 2:
        return rng.uniform(room.x0, room.x1), room.y0 + gap, 2
    return room.x1 - gap, rng.uniform(room.y0, room.y1), 3


def _seat_chairs(rng, table: Rect, room: Rect, cfg: FurnitureConfig, try_place) -> None:
    """Up to ``chairs_per_table`` chairs around a table, backs turned away from it."""
    cx, cy = table.center
    sides = [(cx, table.y0 - 0.35, 2), (cx, table.y1 + 0.35, 0), (table.x0 - 0.35, cy, 1), (table.x1 + 0.35, cy, 3)]
    for i in rng.permutation(4)[: int(rng.integers(cfg.chairs_per_table[0], cfg.chairs_per_table[1] + 1))]:
        try_place("chair", room, spot=sides[i])


def _decor(rng, layout: Layout, room_index: int, palette: Palette, cfg: FurnitureConfig,
           layout_cfg: LayoutConfig) -> list[Part]:
    """Framed pictures on the walls of one room: landmarks that make views distinctive."""
    r = layout.rooms[room_index].rect
    half, depth = layout_cfg.wall_thickness / 2, 0.02
    doors = layout.doors_of(room_index)
    parts = []
    for _ in range(int(rng.integers(cfg.decor_per_room[0], cfg.decor_per_room[1] + 1))):
        side = int(rng.integers(4))
        vertical = side < 2
        lo_, hi_ = (r.y0, r.y1) if vertical else (r.x0, r.x1)
        if hi_ - lo_ < 1.6:
            continue
        width = rng.uniform(0.4, min(1.2, hi_ - lo_ - 1.0))
        a = rng.uniform(lo_ + 0.4, hi_ - 0.4 - width)
        coord = (r.x0, r.x1, r.y0, r.y1)[side]
        if any(d.vertical == vertical and abs(d.coord - coord) < 1e-6 and a < d.span[1] + 0.1
               and d.span[0] - 0.1 < a + width for d in doors):
            continue
        inward = 1 if side in (0, 2) else -1
        z0 = rng.uniform(0.9, 1.3)
        z1 = z0 + rng.uniform(0.4, 0.8)
        t0, t1 = sorted((coord + inward * half, coord + inward * (half + depth)))
        m = 0.06  # frame border
        t2, t3 = sorted((coord + inward * half, coord + inward * (half + depth + 0.005)))
        frame = (t0, a, z0), (t1, a + width, z1)
        inner = (t2, a + m, z0 + m), (t3, a + width - m, z1 - m)
        if not vertical:  # swap (across, along) into (x, y)
            frame = tuple((p[1], p[0], p[2]) for p in frame)
            inner = tuple((p[1], p[0], p[2]) for p in inner)
        n = len(parts)
        parts.append(Part(f"frame_{room_index}_{n}", "decor", palette.decor(rng), [Box.from_bounds(*frame)]))
        parts.append(Part(f"picture_{room_index}_{n + 1}", "decor", palette.decor(rng), [Box.from_bounds(*inner)]))
    return parts
