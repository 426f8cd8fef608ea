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
from flona.io import create_exclusively, is_temporary, remove_tree
from flona.planning.route import RouteGrid
from flona.scenes import SIZE_CLASSES, FurnitureConfig, LayoutConfig, floor_plan, generate_scene, map_frame_for
from flona.scenes import traversability_map
from flona.sim.camera import CameraConfig

FORMAT_VERSION = 3  # 2: map folders and files named as in the released data (layout module); 3: every evaluation
#                    pair has its trajectory file (frameless where never trained on), 3-channel floor plans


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
        rendered = experts + [r for (r, _), _ in recovery]
        for k, episode in enumerate(rendered):
            traj = episode.as_array()
            frames = [world.render(x, y, yaw) for (x, y), yaw in zip(episode.positions, episode.yaws)]
            n = writer.write_episode(k, traj, frames)
            images += n
            if k < len(experts):
                pairs.append(_pair(k, episode, planner))
            if report:
                report(1, n)
    evaluated = task.split in ("val", "test")  # rollouts during training run on the val scenes' pairs
    frameless = []
    if evaluated:  # more evaluation pairs than rendered episodes: their expert trajectory without frames
        while len(pairs) < spec.test_pairs_per_scene:
            episode = sample_episode(rng, planner)
            k = len(rendered) + len(frameless)  # after every rendered trajectory (the val scenes' off-path ones too)
            writer.write_trajectory(k, episode.as_array())
            frameless.append(k)
            pairs.append(_pair(k, episode, planner))
    writer.write_json(L.SCENE_META_FILE, {
        "name": task.name, "split": task.split, "size_class": task.size_class, "seed": task.seed,
        "area_m2": scene.area, "resolution": frame.resolution, "map_shape": [frame.height, frame.width],
        "camera": dataclasses.asdict(spec.camera), "episodes": dataclasses.asdict(spec.episodes),
        "recovery_trajs": {str(len(experts) + i): {"goal": expert.goal.tolist(), "frames_to_goal": whole}
                           for i, ((_, whole), expert) in enumerate(recovery)},
        L.FRAMELESS_KEY: frameless,
        "obstacle_band": list(spec.maps.obstacle_band), "scene": scene.to_dict()})
    if evaluated:
        writer.write_json(L.TEST_EPISODES_FILE, pairs[:spec.test_pairs_per_scene])
    writer.commit()
    return {"name": task.name, "side": frame.width, "images": images}


def _pair(k: int, episode, planner: ExpertPlanner) -> dict:
    """A fixed evaluation pair of trajectory ``k`` (``traj_<k>/traj_<k>.npy`` holds the expert's way from start to
    goal, with frames or without): ``shortest_path_length`` is the geodesic (SPL's l), ``expert_path_length`` the
    expert's path, longer where it keeps clearance. (Format-2 worlds kept the way of a pair without frames in
    the pair itself, as ``expert_path``, every 6th position; readers still take it.)"""
    return {"traj": k, "start": episode.positions[0].tolist(), "start_yaw": float(episode.yaws[0]),
            "goal": episode.positions[-1].tolist(),
            "shortest_path_length": planner.geodesic_length(episode.start, episode.goal),
            "expert_path_length": episode.length}


def _is_own_temporary(path: Path) -> bool:
    """A temporary file left beside ``world.json`` while a job writes it."""
    return is_temporary(path) and path.name.startswith(f".{L.WORLD_FILE}.")


def _prepare_root(root: Path, record: dict, overwrite: bool) -> None:
    """Create ``root`` or check that what is there is this very world (so resuming is safe). Jobs that start
    together on the same ``root`` (the shards of one world) agree: one creates ``world.json``, the others find
    it and check it."""
    world_file = root / L.WORLD_FILE
    if root.exists() and not root.is_dir():
        raise ConfigError(f"out_dir={root} is a file, not a folder: out_dir names the folder to write the world in")
    data = (json.dumps(record, indent=1, sort_keys=False) + "\n").encode()
    replaced = False
    while True:
        if world_file.is_file():
            found = json.loads(world_file.read_text())
            if found == record:
                return
            if not overwrite and found.get("format") != record["format"]:
                raise ValueError(f"{root} holds a world in format {found.get('format')} ({world_file}), this flona "
                                 f"writes format {record['format']}; it still reads as it is; to resume or extend "
                                 "it, regenerate it with overwrite=true (or choose another out_dir)")
            if not overwrite or replaced:
                raise ConfigError(f"{root} holds a world made with other parameters ({world_file}); choose another "
                                  "out_dir or pass overwrite=true to replace it")
            shutil.rmtree(root)
            replaced = True
        elif root.is_dir() and any(not _is_own_temporary(p) for p in root.iterdir()):
            if world_file.is_file():  # another job created it meanwhile
                continue
            if not overwrite or replaced:
                raise ConfigError(f"{root} is not empty and holds no {L.WORLD_FILE}: refusing to write a world "
                                  "there (choose another out_dir, or overwrite=true to replace its contents)")
            shutil.rmtree(root)
            replaced = True
        root.mkdir(parents=True, exist_ok=True)
        if create_exclusively(world_file, data):
            return


def world_progress(root: str | Path, world: DictConfig | WorldSpec | None = None,
                   seed: int | None = None) -> tuple[int, int] | None:
    """(complete scenes, planned scenes) of the world ``world`` at ``root``; without ``world``, of the world its
    ``world.json`` records (None where there is none, or one of another format)."""
    root = Path(root)
    if world is None:
        try:
            record = json.loads((root / L.WORLD_FILE).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(record, dict) or record.get("format") != FORMAT_VERSION:
            return None
        world, seed = OmegaConf.create(record["world"]), int(record["seed"])
    tasks = plan_world(world, seed)
    scenes_dir = L.scenes_dir_name(len(tasks))
    return sum(is_complete(root, scenes_dir, t.split, t.name) for t in tasks), len(tasks)


def _finish_world(root: Path, scenes_dir: str, tasks: list[SceneTask]) -> bool:
    """Once every scene of the world is complete (checked on disk, whoever built them): write the world-level
    files and remove the staging folder; returns whether the world is complete. Safe when several jobs finish
    at once: the files are computed from the scenes, so they write the same bytes, each renamed into place."""
    if not all(is_complete(root, scenes_dir, t.split, t.name) for t in tasks):
        return False
    write_floor_shapes(root, {t.name: _map_side(root, t.name) for t in tasks})
    staging = root / L.STAGING_DIR
    if staging.exists():
        remove_tree(staging)
    return True


def check_shards(shards, shard) -> tuple[int, int]:
    """``shards`` (>= 1) and ``shard`` (0 .. shards-1) as ints, or a ConfigError naming them."""
    for key, value in (("shards", shards), ("shard", shard)):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
    if shards < 1:
        raise ConfigError(f"shards must be at least 1, got {shards}")
    if not 0 <= shard < shards:
        raise ConfigError(f"shard must lie in 0 .. shards-1 = 0 .. {shards - 1}, got {shard} (a multirun over every "
                          f"shard: shard=$(seq -s, 0 {shards - 1}))")
    return shards, shard


def _worker(args):
    root, scenes_dir, task, spec, progress = args
    return build_scene(root, scenes_dir, task, spec, report=lambda e, i: progress.put((e, i)))


def generate_world(root: str | Path, world: DictConfig, seed: int = 0, workers: int = 1, overwrite: bool = False,
                   show_progress: bool = True, shards: int = 1, shard: int = 0) -> dict:
    """Generate (or finish generating) the world ``world`` at ``root``; returns a summary dict.

    With ``shards`` > 1 this call builds only its slice of the scenes (every ``shards``-th of ``plan_world``'s
    list, from number ``shard``), for jobs that build one world together (``python -m flona.generate -m
    shards=K shard=0,...,K-1``); whichever job finds every scene complete when it ends writes the world-level
    files, so the world is complete when the last job ends, byte for byte the world one process makes."""
    root = Path(root)
    shards, shard = check_shards(shards, shard)
    if overwrite and shards > 1:
        raise ConfigError("overwrite=true replaces the world at out_dir, which the other shards are writing: "
                          "remove it first (or run one command with overwrite=true), then start the shards")
    spec = WorldSpec.from_config(world)
    tasks = plan_world(spec, seed)
    scenes_dir = L.scenes_dir_name(len(tasks))
    _prepare_root(root, {"format": FORMAT_VERSION, "seed": int(seed),
                         "world": OmegaConf.to_container(world, resolve=True)}, overwrite)
    mine = tasks[shard::shards]
    todo = [t for t in mine if not is_complete(root, scenes_dir, t.split, t.name)]
    total_images, start = 0, time.perf_counter()
    desc = f"world {spec.name}" + (f" shard {shard}/{shards}" if shards > 1 else "")
    bar = tqdm(total=len(mine), initial=len(mine) - len(todo), unit="scene", disable=not show_progress, desc=desc)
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
    complete = _finish_world(root, scenes_dir, tasks)
    return {"root": str(root), "scenes": len(tasks), "generated": len(todo), "images": total_images,
            "seconds": time.perf_counter() - start, "shard": shard, "shards": shards, "shard_scenes": len(mine),
            "complete": complete,
            "complete_scenes": sum(is_complete(root, scenes_dir, t.split, t.name) for t in tasks)}


def _map_side(root: Path, name: str) -> int:
    from flona.io import read_image

    return int(read_image(L.map_dir(root, name) / L.MAP_FILE, grey=True).shape[1])
