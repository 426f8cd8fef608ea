"""Procedural room layouts: a rectangular footprint cut into rooms (and, in large scenes, a corridor)
by binary space partitioning, with doors that connect every room.

All coordinates are metres in the world frame; the footprint is centred on the origin.
Walls lie on the room edges (their centre lines), so rooms tile the footprint exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SIZE_CLASSES = ("small", "medium", "large")  # < 20 m^2, 20-80 m^2, > 80 m^2 (the paper's classes)
GRID = 0.05  # split positions are snapped to this many metres so shared edges compare exactly


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [y0, y1] in metres."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.width * self.height

    @property
    def center(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    def inset(self, d: float) -> "Rect":
        return Rect(self.x0 + d, self.y0 + d, self.x1 - d, self.y1 - d)

    def intersects(self, other: "Rect") -> bool:
        return self.x0 < other.x1 and other.x0 < self.x1 and self.y0 < other.y1 and other.y0 < self.y1

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class Door:
    """An opening in the wall between rooms ``rooms[0]`` and ``rooms[1]``.

    ``vertical`` walls lie on the line x = ``coord`` (the door spans y in ``span``);
    horizontal walls lie on y = ``coord`` (the door spans x in ``span``).
    """

    rooms: tuple[int, int]
    vertical: bool
    coord: float
    span: tuple[float, float]

    @property
    def width(self) -> float:
        return self.span[1] - self.span[0]

    @property
    def center(self) -> tuple[float, float]:
        mid = (self.span[0] + self.span[1]) / 2
        return (self.coord, mid) if self.vertical else (mid, self.coord)


@dataclass
class Room:
    index: int
    rect: Rect
    corridor: bool = False


@dataclass
class Layout:
    footprint: Rect
    rooms: list[Room]
    doors: list[Door] = field(default_factory=list)

    def doors_of(self, room: int) -> list[Door]:
        return [d for d in self.doors if room in d.rooms]

    def reachable_rooms(self, start: int = 0) -> set[int]:
        """Rooms reachable from ``start`` through doors (breadth-first search)."""
        seen, frontier = {start}, [start]
        while frontier:
            room = frontier.pop()
            for door in self.doors_of(room):
                other = door.rooms[1] if door.rooms[0] == room else door.rooms[0]
                if other not in seen:
                    seen.add(other)
                    frontier.append(other)
        return seen


@dataclass(frozen=True)
class LayoutConfig:
    area: dict  # size class -> [min, max] m^2 of the footprint
    aspect: tuple[float, float] = (1.0, 1.8)
    max_room_area: float = 18.0
    min_room_side: float = 2.2
    corridor_min_area: float = 80.0
    corridor_width: tuple[float, float] = (1.3, 1.8)
    door_width: tuple[float, float] = (0.85, 1.0)
    extra_door_prob: float = 0.3
    wall_thickness: float = 0.12
    wall_height: float = 2.6
    door_height: float = 2.1

    def __post_init__(self):
        missing = [c for c in SIZE_CLASSES if c not in self.area]
        if missing:
            raise ValueError(f"world.layout.area needs a [min, max] area for {missing}")
        if self.door_width[0] < 0.8:
            raise ValueError(f"world.layout.door_width must start at >= 0.8 m, got {list(self.door_width)}")

    @property
    def door_margin(self) -> float:
        """Distance kept between a door and the corner of its wall, metres."""
        return self.wall_thickness / 2 + 0.1


def _snap(v: float) -> float:
    return round(v / GRID) * GRID


def _bsp(rng: np.random.Generator, rect: Rect, cfg: LayoutConfig) -> list[Rect]:
    """Split ``rect`` recursively until its pieces are at most ``max_room_area``."""
    horizontal_cut = rect.height > rect.width  # cut across the longer side
    side = rect.height if horizontal_cut else rect.width
    if rect.area <= cfg.max_room_area or side < 2 * cfg.min_room_side:
        return [rect]
    lo = (rect.y0 if horizontal_cut else rect.x0) + cfg.min_room_side
    hi = (rect.y1 if horizontal_cut else rect.x1) - cfg.min_room_side
    cut = _snap(rng.uniform(lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo)) if hi > lo else (lo + hi) / 2)
    if horizontal_cut:
        a, b = Rect(rect.x0, rect.y0, rect.x1, cut), Rect(rect.x0, cut, rect.x1, rect.y1)
    else:
        a, b = Rect(rect.x0, rect.y0, cut, rect.y1), Rect(cut, rect.y0, rect.x1, rect.y1)
    return _bsp(rng, a, cfg) + _bsp(rng, b, cfg)


def _shared_edge(a: Rect, b: Rect) -> tuple[bool, float, tuple[float, float]] | None:
    """The wall two rooms share, as (vertical, coord, span), or None."""
    for vertical, (a_lo, a_hi, b_lo, b_hi), (sa0, sa1, sb0, sb1) in (
        (True, (a.x1, a.x0, b.x0, b.x1), (a.y0, a.y1, b.y0, b.y1)),
        (False, (a.y1, a.y0, b.y0, b.y1), (a.x0, a.x1, b.x0, b.x1)),
    ):
        for coord_a, coord_b in ((a_lo, b_lo), (a_hi, b_hi)):
            if abs(coord_a - coord_b) < 1e-6:
                span = (max(sa0, sb0), min(sa1, sb1))
                if span[1] > span[0]:
                    return vertical, coord_a, span
    return None


def _make_door(rng, rooms: tuple[int, int], edge, cfg: LayoutConfig) -> Door | None:
    vertical, coord, (lo, hi) = edge
    width = rng.uniform(*cfg.door_width)
    lo, hi = lo + cfg.door_margin, hi - cfg.door_margin - width
    if hi < lo:
        return None
    start = rng.uniform(lo, hi)
    return Door(rooms, vertical, coord, (start, start + width))


def generate_layout(rng: np.random.Generator, size_class: str, cfg: LayoutConfig, max_tries: int = 50) -> Layout:
    """A connected multi-room layout whose footprint area lies in ``cfg.area[size_class]``."""
    if size_class not in SIZE_CLASSES:
        raise ValueError(f"unknown scene size class {size_class!r}; expected one of {SIZE_CLASSES}")
    for _ in range(max_tries):
        area = rng.uniform(*cfg.area[size_class])
        aspect = rng.uniform(*cfg.aspect)
        w, h = _snap(np.sqrt(area * aspect)), _snap(np.sqrt(area / aspect))
        if rng.random() < 0.5:
            w, h = h, w
        footprint = Rect(-w / 2, -h / 2, w / 2, h / 2)
        pieces, corridor = _partition(rng, footprint, cfg)
        rooms = [Room(i, r, corridor=(r == corridor)) for i, r in enumerate(pieces)]
        layout = Layout(footprint, rooms)
        if _connect(rng, layout, cfg):
            return layout
    raise RuntimeError(f"could not build a connected {size_class} layout in {max_tries} tries; check world.layout")


def _partition(rng, footprint: Rect, cfg: LayoutConfig) -> tuple[list[Rect], Rect | None]:
    """Rooms of the footprint; large footprints get a corridor strip across their long side first."""
    long_x = footprint.width >= footprint.height
    short = footprint.height if long_x else footprint.width
    cw = _snap(rng.uniform(*cfg.corridor_width))
    if footprint.area < cfg.corridor_min_area or short < 2 * cfg.min_room_side + cw:
        return _bsp(rng, footprint, cfg), None
    lo = (footprint.y0 if long_x else footprint.x0) + cfg.min_room_side
    hi = (footprint.y1 if long_x else footprint.x1) - cfg.min_room_side - cw
    c0 = _snap(rng.uniform(lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo)))
    f = footprint
    if long_x:
        a, corridor, b = Rect(f.x0, f.y0, f.x1, c0), Rect(f.x0, c0, f.x1, c0 + cw), Rect(f.x0, c0 + cw, f.x1, f.y1)
    else:
        a, corridor, b = Rect(f.x0, f.y0, c0, f.y1), Rect(c0, f.y0, c0 + cw, f.y1), Rect(c0 + cw, f.y0, f.x1, f.y1)
    return _bsp(rng, a, cfg) + [corridor] + _bsp(rng, b, cfg), corridor


def _connect(rng, layout: Layout, cfg: LayoutConfig) -> bool:
    """Doors along a random spanning tree of the room adjacency (corridor first), plus extras."""
    rooms = layout.rooms
    edges = []
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            edge = _shared_edge(rooms[i].rect, rooms[j].rect)
            if edge and edge[2][1] - edge[2][0] >= cfg.door_width[1] + 2 * cfg.door_margin:
                edges.append(((i, j), edge))
    order = rng.permutation(len(edges))
    # corridor edges first so that rooms open onto the corridor, as in real buildings
    order = sorted(order, key=lambda e: not any(rooms[k].corridor for k in edges[e][0]))
    parent = list(range(len(rooms)))

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for e in order:
        (i, j), edge = edges[e]
        joins = find(i) != find(j)
        if joins or rng.random() < cfg.extra_door_prob:
            door = _make_door(rng, (i, j), edge, cfg)
            if door is not None:
                layout.doors.append(door)
                parent[find(i)] = find(j)
    return len(layout.reachable_rooms(0)) == len(rooms)
