"""Structure of a layout as parts: wall slabs with door openings, lintels, floors and ceilings.

Each room owns the inner half of the walls around it (a slab ``wall_thickness / 2`` thick, in the
room's colour), so both faces of a shared wall take the colour of the room they face. Outer walls
get an outer half as well so that every wall is ``wall_thickness`` thick.
"""

from __future__ import annotations

from flona.scenes.appearance import Palette
from flona.scenes.layout import Layout, LayoutConfig, Rect
from flona.scenes.scene import Box, Part

FLOOR_THICKNESS = 0.05
CEILING_THICKNESS = 0.05


def _subtract(span: tuple[float, float], holes: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Pieces of interval ``span`` not covered by ``holes``."""
    pieces, lo = [], span[0]
    for h0, h1 in sorted(holes):
        if h0 > lo:
            pieces.append((lo, min(h0, span[1])))
        lo = max(lo, h1)
    if lo < span[1]:
        pieces.append((lo, span[1]))
    return [p for p in pieces if p[1] - p[0] > 1e-6]


def _slab(vertical: bool, across: tuple[float, float], along: tuple[float, float], z: tuple[float, float]) -> Box:
    """A wall box spanning ``across`` the wall line, ``along`` it, and heights ``z``."""
    (t0, t1), (a, b) = across, along
    lo, hi = ((t0, a, z[0]), (t1, b, z[1])) if vertical else ((a, t0, z[0]), (b, t1, z[1]))
    return Box.from_bounds(lo, hi)


def _edge_slabs(layout: Layout, room: int, cfg: LayoutConfig) -> list[Box]:
    """Wall slabs along the four edges of one room, cut where its doors are, with lintels above."""
    r: Rect = layout.rooms[room].rect
    f = layout.footprint
    half = cfg.wall_thickness / 2
    boxes = []
    # (vertical wall?, line coordinate, span along the line, direction into the room, outer wall?)
    edges = [(True, r.x0, (r.y0, r.y1), +1, r.x0 == f.x0), (True, r.x1, (r.y0, r.y1), -1, r.x1 == f.x1),
             (False, r.y0, (r.x0, r.x1), +1, r.y0 == f.y0), (False, r.y1, (r.x0, r.x1), -1, r.y1 == f.y1)]
    for vertical, coord, span, inward, outer in edges:
        holes = [d.span for d in layout.doors_of(room) if d.vertical == vertical and abs(d.coord - coord) < 1e-6]
        across = tuple(sorted((coord - inward * half if outer else coord, coord + inward * half)))
        boxes += [_slab(vertical, across, piece, (0.0, cfg.wall_height)) for piece in _subtract(span, holes)]
        boxes += [_slab(vertical, across, hole, (cfg.door_height, cfg.wall_height)) for hole in holes]
    return boxes


def build_structure(layout: Layout, palette: Palette, cfg: LayoutConfig) -> list[Part]:
    parts = []
    for room in layout.rooms:
        r, i = room.rect, room.index
        parts.append(Part(f"walls_{i}", "wall", palette.walls[i], _edge_slabs(layout, i, cfg)))
        parts.append(Part(f"floor_{i}", "floor", palette.floors[i],
                          [Box.from_bounds((r.x0, r.y0, -FLOOR_THICKNESS), (r.x1, r.y1, 0.0))]))
    f = layout.footprint.inset(-cfg.wall_thickness / 2)
    parts.append(Part("ceiling", "ceiling", palette.ceiling,
                      [Box.from_bounds((f.x0, f.y0, cfg.wall_height), (f.x1, f.y1, cfg.wall_height + CEILING_THICKNESS))]))
    return parts
