"""Procedural indoor scenes: layouts, furniture, meshes, floor plans and traversability maps."""

from flona.scenes.furniture import FurnitureConfig
from flona.scenes.generator import generate_scene
from flona.scenes.layout import SIZE_CLASSES, LayoutConfig
from flona.scenes.maps import floor_plan, map_frame_for, traversability_map
from flona.scenes.scene import Box, Part, Scene

__all__ = ["Box", "FurnitureConfig", "LayoutConfig", "Part", "SIZE_CLASSES", "Scene", "floor_plan",
           "generate_scene", "map_frame_for", "traversability_map"]
