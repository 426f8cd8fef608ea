"""Per-scene colour palettes, so that images tell rooms and scenes apart."""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

RGBA = tuple[float, float, float, float]


def _hsv(h: float, s: float, v: float) -> RGBA:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, float(np.clip(s, 0, 1)), float(np.clip(v, 0, 1)))
    return (round(r, 4), round(g, 4), round(b, 4), 1.0)


@dataclass
class Palette:
    """Colours of one scene: a wall and floor colour per room, one ceiling, furniture drawn per piece."""

    walls: list[RGBA]
    floors: list[RGBA]
    ceiling: RGBA
    furniture_hue: float

    def furniture(self, rng: np.random.Generator) -> RGBA:
        # furniture hues cluster around a scene-wide style, with some odd pieces
        hue = self.furniture_hue + rng.normal(0, 0.08) if rng.random() < 0.7 else rng.random()
        return _hsv(hue, rng.uniform(0.2, 0.8), rng.uniform(0.25, 0.85))

    @staticmethod
    def decor(rng: np.random.Generator) -> RGBA:
        return _hsv(rng.random(), rng.uniform(0.5, 1.0), rng.uniform(0.4, 1.0))


def sample_palette(rng: np.random.Generator, n_rooms: int) -> Palette:
    wall_hue = rng.random()
    floor_hue = rng.uniform(0.02, 0.12)  # wood and terracotta tones, with occasional greys
    walls = [_hsv(wall_hue + rng.normal(0, 0.15), rng.uniform(0.05, 0.45), rng.uniform(0.65, 0.95))
             for _ in range(n_rooms)]
    floors = [_hsv(floor_hue + rng.normal(0, 0.05), rng.uniform(0.0, 0.6), rng.uniform(0.3, 0.7))
              for _ in range(n_rooms)]
    ceiling = _hsv(wall_hue, rng.uniform(0.0, 0.1), rng.uniform(0.85, 1.0))
    return Palette(walls, floors, ceiling, rng.random())
