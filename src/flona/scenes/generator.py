"""One procedural scene from a seed: layout, structure, palette, furniture and decor."""

from __future__ import annotations

import numpy as np

from flona.scenes.appearance import sample_palette
from flona.scenes.building import build_structure
from flona.scenes.furniture import FurnitureConfig, furnish
from flona.scenes.layout import LayoutConfig, generate_layout
from flona.scenes.scene import Scene


def generate_scene(name: str, size_class: str, seed: int, layout_cfg: LayoutConfig,
                   furniture_cfg: FurnitureConfig) -> Scene:
    """The same (name, size_class, seed, configs) always gives the same scene."""
    rng = np.random.default_rng(seed)
    layout = generate_layout(rng, size_class, layout_cfg)
    palette = sample_palette(rng, len(layout.rooms))
    structure = build_structure(layout, palette, layout_cfg)
    walls = [p for p in structure if p.kind == "wall"]
    furniture = furnish(rng, layout, walls, palette, furniture_cfg, layout_cfg)
    return Scene(name, size_class, seed, layout, structure + furniture)
