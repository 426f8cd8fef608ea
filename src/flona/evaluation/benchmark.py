"""The evaluation benchmark of a dataset: its fixed test episodes and what rollouts need of their scenes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flona.data.inputs import InputConfig
from flona.data.reader import DatasetError, FloNaDataset
from flona.evaluation.episode import EpisodeSpec
from flona.evaluation.rollout import SceneAssets
from flona.planning.grid import free_space
from flona.planning.paths import resample
from flona.planning.route import RouteGrid
from flona.scenes import Scene
from flona.sim.camera import CameraConfig


@dataclass
class Benchmark:
    episodes: list[EpisodeSpec]
    scenes: dict[str, SceneAssets]
    camera: CameraConfig


class BlockedRoutes:
    """Whether a floor-plan route (the route cue's, ``inputs``' settings: walls only) runs into furniture: a point
    of it, every 2 cm, where the robot (``inputs.route_radius``) would touch the traversability map's obstacles.
    Evaluation-side knowledge: it splits the metrics (``route_blocked``), no agent reads it."""

    def __init__(self, assets: SceneAssets, inputs: InputConfig = InputConfig(condition="relative")):
        self.frame = assets.frame
        self.routes = RouteGrid(assets.floor_plan, self.frame, inputs.route_radius, inputs.route_cell,
                                inputs.route_clearance)
        self.free = free_space(assets.trav_map, inputs.route_radius, self.frame.resolution)

    def __call__(self, start, goal) -> bool:
        frame = self.frame
        path = resample(self.routes.route(np.asarray(start, float), np.asarray(goal, float), smooth=False), 0.02)
        rows, cols = frame.world_to_index(path)
        inside = frame.contains(path)
        free = self.free[np.clip(rows, 0, frame.height - 1), np.clip(cols, 0, frame.width - 1)]
        return bool((~inside | ~free).any())


def load_benchmark(ds: FloNaDataset, split: str = "test", max_episodes: int | None = None,
                   camera: CameraConfig | None = None) -> Benchmark:
    """The fixed start/goal pairs of every ``split`` scene (``test_episodes.json``), in scene order.

    ``max_episodes`` keeps a subset spread over the scenes (round robin). Rollouts need the scene geometry
    that generated worlds keep in ``scene.json``; the official data has none, so it cannot be rolled out here.
    Worlds of an older flona stored the expert's path length as ``shortest_path_length``: there the geodesic
    is computed now, as the generator computes it. Each episode also learns whether its floor-plan route is
    blocked by furniture (``route_blocked``, the default route cue's settings).
    """
    per_scene, scenes, cameras = [], {}, set()
    for entry in ds.scenes(split):
        meta, pairs = ds.scene_meta(entry.name), ds.test_episodes(entry.name)
        if meta is None or "scene" not in meta:
            raise DatasetError(f"{entry.dir}: no scene.json with the scene geometry; rollouts need a generated "
                               "world (python -m flona.generate)")
        if not pairs:
            raise DatasetError(f"{entry.dir}: no test_episodes.json with start/goal pairs; a generated world has "
                               "one per test scene (python -m flona.generate)")
        assets = scenes[entry.name] = SceneAssets(Scene.from_dict(meta["scene"]), ds.floor_plan(entry.name),
                                                  ds.trav_map(entry.name), ds.map_frame(entry.name))
        cameras.add(tuple(sorted(meta["camera"].items())))
        specs, planner, blocked = [], None, BlockedRoutes(assets)
        for p in pairs:
            expert = (np.asarray(p["expert_path"], float) if "expert_path" in p
                      else ds.trajectory(entry.name, p["traj"])[:, :2])
            if "expert_path_length" in p:
                geodesic, expert_length = float(p["shortest_path_length"]), float(p["expert_path_length"])
            else:  # an older world: its shortest_path_length is the expert's
                planner = planner or _planner(ds, entry.name, meta)
                geodesic = planner.geodesic_length(np.asarray(p["start"]), np.asarray(p["goal"]))
                expert_length = float(p["shortest_path_length"])
            specs.append(EpisodeSpec(entry.name, int(p["traj"]), (*p["start"], float(p["start_yaw"])),
                                     tuple(p["goal"]), geodesic, expert_path=expert, expert_path_length=expert_length,
                                     route_blocked=blocked(p["start"], p["goal"])))
        per_scene.append(specs)
    if not per_scene:
        raise DatasetError(f"no {split} scenes in {ds.root}")
    if camera is None:
        if len(cameras) != 1:
            raise DatasetError(f"the {split} scenes were rendered with different cameras; pass one explicitly")
        camera = CameraConfig(**dict(next(iter(cameras))))
    episodes = [e for row in _round_robin(per_scene) for e in row]
    if max_episodes is not None:
        episodes = episodes[:max_episodes]
    used = {e.scene for e in episodes}
    return Benchmark(episodes, {k: v for k, v in scenes.items() if k in used}, camera)


def _planner(ds: FloNaDataset, scene: str, meta: dict):
    """The generator's planner of ``scene`` (its episode settings from scene.json), for geodesic lengths."""
    from flona.config import to_dataclass
    from flona.data.episodes import EpisodeConfig, ExpertPlanner

    known = {f for f in EpisodeConfig.__dataclass_fields__}
    cfg = to_dataclass(EpisodeConfig, {k: v for k, v in meta.get("episodes", {}).items() if k in known},
                       f"{scene}/scene.json episodes")
    return ExpertPlanner(ds.trav_map(scene), ds.map_frame(scene), cfg)


def _round_robin(lists: list[list]) -> list[list]:
    """[[a0, a1], [b0]] -> [[a0, b0], [a1]]: the first k items cover as many scenes as possible."""
    depth = max(len(x) for x in lists)
    return [[x[i] for x in lists if i < len(x)] for i in range(depth)]

