"""Generate a whole FloNa-style world: plan the scenes, build each (scene, maps, episodes, frames),
write them in the official layout, in parallel worker processes, resumably."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import queue
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from flona.config import to_dataclass
from flona.data import layout as L
from flona.data.episodes import EpisodeConfig, ExpertPlanner, sample_episode, sample_recovery, sample_route_recovery
from flona.data.writer import SceneWriter, is_complete, write_floor_shapes
from flona.errors import ConfigError
from flona.io import atomic_write_json
from flona.planning.route import RouteGrid
from flona.scenes import SIZE_CLASSES, FurnitureConfig, LayoutConfig, floor_plan, generate_scene, map_frame_for
from flona.scenes import traversability_map
from flona.sim.camera import CameraConfig

FORMAT_VERSION = 2  # 2: map folders and files named as in the released data (layout module)


@dataclass(frozen=True)
class MapsConfig:
    resolution: float = 0.01  # metres per pixel
    margin: float = 0.5  # metres of map around the footprint
    obstacle_band: tuple[float, float] = (0.15, 1.70)  # metres above the floor


@dataclass(frozen=True)
class WorldSpec:
    """A world preset (conf/world/*.yaml), checked: unknown keys anywhere are named in the error."""

    name: str
    scenes: dict  # size class -> number of scenes
    test_fraction: float
    val_scenes: int  # validation scenes drawn like the train scenes, beyond ``scenes``
    episodes_per_scene: dict  # size class -> episodes per scene
    test_pairs_per_scene: int
    layout: LayoutConfig
    furniture: FurnitureConfig
    maps: MapsConfig
    episodes: EpisodeConfig
    camera: CameraConfig

    @classmethod
    def from_config(cls, world: DictConfig) -> "WorldSpec":
        values = OmegaConf.to_container(world, resolve=True)
        sections = {"layout": LayoutConfig, "furniture": FurnitureConfig, "maps": MapsConfig,
                    "episodes": EpisodeConfig, "camera": CameraConfig}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"world: unknown key(s) {unknown}; known keys: {sorted(known)}")
        for key, section in sections.items():
            values[key] = to_dataclass(section, values.get(key, {}), f"world.{key}")
        for key in ("scenes", "episodes_per_scene"):
            bad = sorted(set(values[key]) - set(SIZE_CLASSES))
            if bad:
                raise ConfigError(f"world.{key}: unknown size class(es) {bad}; expected {list(SIZE_CLASSES)}")
        if not 0.0 <= values["test_fraction"] < 1.0:
            raise ConfigError(f"world.test_fraction must lie in [0, 1), got {values['test_fraction']}")
        if not isinstance(values["val_scenes"], int) or values["val_scenes"] < 0:
            raise ConfigError(f"world.val_scenes must be an integer >= 0, got {values['val_scenes']!r}")
        return cls(**values)


@dataclass(frozen=True)
class SceneTask:
    index: int
    name: str  # <Scene>_<floor>, as the official names
    size_class: str
    split: str
    seed: int
    episodes: int


def _spread(n: int, k: int) -> list[int]:
    """``k`` indices spread evenly over ``range(n)``."""
    return [int((j + 0.5) * n / k) for j in range(k)]


def plan_world(world: DictConfig | WorldSpec, seed: int) -> list[SceneTask]:
    """Every scene of the world: train and test scenes (test spread evenly over the size classes), then
    ``val_scenes`` validation scenes with the size classes in the same shares, numbered after them. A scene's
    seed depends on its number alone, so the train and test scenes do not change with ``val_scenes``."""
    spec = world if isinstance(world, WorldSpec) else WorldSpec.from_config(world)
    sizes = [c for c in SIZE_CLASSES for _ in range(int(spec.scenes.get(c, 0)))]
    n = len(sizes)
    if n == 0:
        raise ConfigError("world.scenes asks for no scenes at all")
    n_test = min(n - 1, max(1, round(n * spec.test_fraction))) if spec.test_fraction > 0 and n > 1 else 0
    test = set(_spread(n, n_test))
    splits = ["test" if i in test else "train" for i in range(n)]
    val_sizes = [sizes[i] for i in _spread(n, spec.val_scenes)]
    seeds = np.random.SeedSequence(seed).generate_state(n + len(val_sizes))  # a prefix does not depend on the count
    return [SceneTask(i, f"{c.capitalize()}{i:03d}_0", c, split, int(seeds[i]), int(spec.episodes_per_scene.get(c, 0)))
            for i, (c, split) in enumerate(zip(sizes + val_sizes, splits + ["val"] * len(val_sizes)))]


def build_scene(root: Path, scenes_dir: str, task: SceneTask, spec: WorldSpec, report=None) -> dict:
    """Build, render and write one scene; ``report(episodes, images)`` is called after each episode."""
    from flona.sim.world import SimWorld  # pybullet only where scenes are rendered

    scene = generate_scene(task.name, task.size_class, task.seed, spec.layout, spec.furniture)
    frame = map_frame_for(scene, spec.maps.resolution, spec.maps.margin)
    plan = floor_plan(scene, frame, spec.maps.obstacle_band)
    trav = traversability_map(scene, frame, spec.maps.obstacle_band)
    planner = ExpertPlanner(trav, frame, spec.episodes)
    rng = np.random.default_rng([task.seed, 1])
    recovery_rng = np.random.default_rng([task.seed, 2])  # its own stream: expert episodes do not depend on it
    writer = SceneWriter(root, scenes_dir, task.split, task.name)
    writer.write_maps(plan, trav)
    pairs, recovery, images = [], [], 0
    experts = [sample_episode(rng, planner) for _ in range(task.episodes)]
    if task.split in ("train", "val"):  # validation scenes are drawn like the train scenes
        for expert in experts:
            for _ in range(spec.episodes.recovery_per_episode):
                if (drawn := sample_recovery(recovery_rng, planner, expert)) is not None:
                    recovery.append((drawn, expert))
        e = spec.episodes
        if e.route_recovery_per_episode:  # the floor-plan route as the route cue builds it (walls only)
            floor_routes = RouteGrid(plan, frame, e.robot_radius, e.planning_cell, e.clearance, e.clearance_weight)
            route_rng = np.random.default_rng([task.seed, 3])
            for expert in experts:
                for _ in range(e.route_recovery_per_episode):
                    if (drawn := sample_route_recovery(route_rng, planner, expert, floor_routes)) is not None:
                        recovery.append((drawn, expert))
    with SimWorld(spec.camera) as world:
        world.load_scene(scene)
        for k, episode in enumerate(experts + [r for (r, _), _ in recovery]):
            traj = episode.as_array()
            frames = [world.render(x, y, yaw) for (x, y), yaw in zip(episode.positions, episode.yaws)]
            n = writer.write_episode(k, traj, frames)
            images += n
            if k < len(experts):
                pairs.append(_pair(k, episode, planner))
            if report:
                report(1, n)
    evaluated = task.split in ("val", "test")  # rollouts during training run on the val scenes' pairs
    if evaluated:  # more evaluation pairs than rendered episodes: start, goal and expert path only
        while len(pairs) < spec.test_pairs_per_scene:
            episode = sample_episode(rng, planner)
            pairs.append(_pair(len(pairs), episode, planner, with_path=True))
    writer.write_json(L.SCENE_META_FILE, {
        "name": task.name, "split": task.split, "size_class": task.size_class, "seed": task.seed,
        "area_m2": scene.area, "resolution": frame.resolution, "map_shape": [frame.height, frame.width],
        "camera": dataclasses.asdict(spec.camera), "episodes": dataclasses.asdict(spec.episodes),
        "recovery_trajs": {str(len(experts) + i): {"goal": expert.goal.tolist(), "frames_to_goal": whole}
                           for i, ((_, whole), expert) in enumerate(recovery)},
        "obstacle_band": list(spec.maps.obstacle_band), "scene": scene.to_dict()})
    if evaluated:
        writer.write_json(L.TEST_EPISODES_FILE, pairs[:spec.test_pairs_per_scene])
    writer.commit()
    return {"name": task.name, "side": frame.width, "images": images}


def _pair(k: int, episode, planner: ExpertPlanner, with_path: bool = False) -> dict:
    """A fixed evaluation pair: ``shortest_path_length`` is the geodesic (SPL's l), ``expert_path_length`` the
    expert's path, longer where it keeps clearance; pairs without a rendered episode carry their expert path
    (every 6th frame)."""
    pair = {"traj": k, "start": episode.positions[0].tolist(), "start_yaw": float(episode.yaws[0]),
            "goal": episode.positions[-1].tolist(),
            "shortest_path_length": planner.geodesic_length(episode.start, episode.goal),
            "expert_path_length": episode.length}
    if with_path:
        pair["expert_path"] = np.round(episode.positions[::6], 4).tolist()
    return pair


def _prepare_root(root: Path, record: dict, overwrite: bool) -> None:
    """Create ``root`` or check that what is there is this very world (so resuming is safe)."""
    world_file = root / L.WORLD_FILE
    if root.exists() and any(root.iterdir()):
        if not world_file.is_file():
            if not overwrite:
                raise ConfigError(f"{root} is not empty and holds no {L.WORLD_FILE}: refusing to write a world "
                                 "there (choose another out_dir, or overwrite=true to replace its contents)")
        else:
            found = json.loads(world_file.read_text())
            if found == record:
                return
            if not overwrite and found.get("format") != record["format"]:
                raise ValueError(f"{root} holds a world in format {found.get('format')} ({world_file}), this flona "
                                 f"writes format {record['format']}; it still reads as it is; to resume or extend "
                                 "it, regenerate it with overwrite=true (or choose another out_dir)")
            if not overwrite:
                raise ConfigError(f"{root} holds a world made with other parameters ({world_file}); choose another "
                                 "out_dir or pass overwrite=true to replace it")
        shutil.rmtree(root)
    root.mkdir(parents=True, exist_ok=True)
    atomic_write_json(world_file, record)


def _worker(args):
    root, scenes_dir, task, spec, progress = args
    return build_scene(root, scenes_dir, task, spec, report=lambda e, i: progress.put((e, i)))


def generate_world(root: str | Path, world: DictConfig, seed: int = 0, workers: int = 1, overwrite: bool = False,
                   show_progress: bool = True) -> dict:
    """Generate (or finish generating) the world ``world`` at ``root``; returns a summary dict."""
    root = Path(root)
    spec = WorldSpec.from_config(world)
    tasks = plan_world(spec, seed)
    scenes_dir = L.scenes_dir_name(len(tasks))
    _prepare_root(root, {"format": FORMAT_VERSION, "seed": int(seed),
                         "world": OmegaConf.to_container(world, resolve=True)}, overwrite)
    todo = [t for t in tasks if not is_complete(root, scenes_dir, t.split, t.name)]
    total_images, start = 0, time.perf_counter()
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="scene", disable=not show_progress,
               desc=f"world {spec.name}")
    counts = {"episodes": 0, "images": 0}

    def report(episodes: int, images: int) -> None:
        counts["episodes"] += episodes
        counts["images"] += images
        rate = counts["images"] / max(time.perf_counter() - start, 1e-9)
        bar.set_postfix(episodes=counts["episodes"], img_s=f"{rate:.0f}", refresh=False)
        bar.refresh()

    try:
        if workers <= 1 or len(todo) <= 1:
            for task in todo:
                total_images += build_scene(root, scenes_dir, task, spec, report)["images"]
                bar.update()
        else:
            with mp.get_context("spawn").Manager() as manager:
                progress = manager.Queue()
                with mp.get_context("spawn").Pool(min(workers, len(todo))) as pool:
                    pending = pool.imap_unordered(_worker, [(root, scenes_dir, t, spec, progress) for t in todo])
                    done = 0
                    while done < len(todo):
                        try:
                            total_images += pending.next(timeout=0.2)["images"]
                            done += 1
                            bar.update()
                        except mp.TimeoutError:
                            pass
                        while True:
                            try:
                                report(*progress.get_nowait())
                            except queue.Empty:
                                break
    finally:
        bar.close()
    shapes = {t.name: _map_side(root, t.name) for t in tasks}
    write_floor_shapes(root, shapes)
    staging = root / L.STAGING_DIR
    if staging.exists():
        shutil.rmtree(staging)
    return {"root": str(root), "scenes": len(tasks), "generated": len(todo), "images": total_images,
            "seconds": time.perf_counter() - start}


def _map_side(root: Path, name: str) -> int:
    from flona.io import read_image

    return int(read_image(L.map_dir(root, name) / L.MAP_FILE, grey=True).shape[1])
