"""A generated scene: named parts made of boxes, with their colours, plus the layout they came from.

Every part is a union of axis-aligned boxes; ``Part.mesh()`` builds it as a trimesh mesh, which both
the map rasteriser and the simulator use, so the maps and the rendered world come from one geometry.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np
import trimesh

from flona.scenes.layout import Door, Layout, Rect, Room

# Part kinds. "wall" is the structure the floor plan shows; everything else is invisible to it.
STRUCTURE_KINDS = ("wall",)
PART_KINDS = ("wall", "floor", "ceiling", "furniture", "decor")


@dataclass(frozen=True)
class Box:
    """Axis-aligned box: ``center`` (x, y, z) and full ``size`` (sx, sy, sz), metres."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]

    @classmethod
    def from_bounds(cls, lo, hi) -> "Box":
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        return cls(tuple(((lo + hi) / 2).round(6).tolist()), tuple((hi - lo).round(6).tolist()))


@dataclass
class Part:
    name: str
    kind: str
    color: tuple[float, float, float, float]  # RGBA in [0, 1]
    boxes: list[Box]

    def meshes(self) -> list[trimesh.Trimesh]:
        """One closed triangle mesh per box."""
        meshes = []
        for box in self.boxes:
            m = trimesh.creation.box(extents=box.size)
            m.apply_translation(box.center)
            meshes.append(m)
        return meshes

    def mesh(self) -> trimesh.Trimesh:
        """The part as one triangle mesh (its boxes concatenated)."""
        return trimesh.util.concatenate(self.meshes())


@dataclass
class Scene:
    name: str
    size_class: str
    seed: int
    layout: Layout
    parts: list[Part] = field(default_factory=list)

    @property
    def area(self) -> float:
        return self.layout.footprint.area

    def parts_of(self, *kinds: str) -> list[Part]:
        return [p for p in self.parts if p.kind in kinds]

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "size_class": self.size_class,
            "seed": self.seed,
            "footprint": asdict(self.layout.footprint),
            "rooms": [{"index": r.index, "rect": asdict(r.rect), "corridor": r.corridor} for r in self.layout.rooms],
            "doors": [asdict(d) for d in self.layout.doors],
            "parts": [
                {"name": p.name, "kind": p.kind, "color": list(p.color), "boxes": [asdict(b) for b in p.boxes]}
                for p in self.parts
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Scene":
        try:
            layout = Layout(
                Rect(**d["footprint"]),
                [Room(r["index"], Rect(**r["rect"]), r["corridor"]) for r in d["rooms"]],
                [Door(tuple(x["rooms"]), x["vertical"], x["coord"], tuple(x["span"])) for x in d["doors"]],
            )
            parts = [
                Part(p["name"], p["kind"], tuple(p["color"]),
                     [Box(tuple(b["center"]), tuple(b["size"])) for b in p["boxes"]])
                for p in d["parts"]
            ]
            return cls(d["name"], d["size_class"], int(d["seed"]), layout, parts)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"scene description is missing or has a malformed field: {exc}") from exc

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)
