"""Read a FloNa dataset (official or generated) with errors that name the missing or broken file."""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from flona.data import layout as L
from flona.errors import DatasetError
from flona.io import read_image
from flona.map_frame import DEFAULT_RESOLUTION, MapFrame


@dataclass(frozen=True)
class SceneEntry:
    name: str  # <Scene>_<floor>
    split: str  # train | val | test (a scene held out of train/ for validation is "val")
    dir: Path


def find_scenes_dir(root: Path) -> str:
    """The one ``scenes_<N>`` folder of ``root``."""
    found = sorted(p.name for p in Path(root).glob("scenes_*") if p.is_dir())
    if len(found) != 1:
        raise DatasetError(f"expected exactly one scenes folder (scenes_<N>) in {root}, found {found}")
    return found[0]


def read_trajectory(path: Path) -> np.ndarray:
    """(T, 4) float64 [x, y, hx, hy] metres; raises DatasetError naming the file if it is unusable."""
    if not path.is_file():
        raise DatasetError(f"trajectory file not found: {path}")
    try:
        traj = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises several kinds for truncated or foreign files
        raise DatasetError(f"unreadable trajectory {path}: {exc}") from None
    if traj.ndim != 2 or traj.shape[1] != 4 or traj.shape[0] < 1:
        raise DatasetError(f"trajectory {path}: expected (T, 4) [x, y, hx, hy], got {traj.shape}")
    traj = traj.astype(np.float64)
    if not np.isfinite(traj).all():
        raise DatasetError(f"trajectory {path}: contains NaN or inf")
    return traj


class FloNaDataset:
    """Index of a dataset root; reads maps, trajectories and frames on demand.

    ``holdout`` names scenes of ``train/`` that count as the ``val`` split (validation scenes of data that has
    no ``val/`` folder, such as the released data; ``flona.data.splits`` chooses them)."""

    def __init__(self, root: str | Path, scenes_dir: str | None = None, holdout: tuple[str, ...] = ()):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"dataset root not found: {self.root}" if not self.root.exists() else
                               f"dataset root {self.root} is a file, not a folder: data.root names the folder "
                               "that holds scenes_<N>/ and trav_maps/")
        self.scenes_dir = scenes_dir or find_scenes_dir(self.root)
        self._scenes: dict[str, SceneEntry] = {}
        for split in L.SPLITS:
            for d in sorted((self.root / self.scenes_dir / split).glob("*")):
                if d.is_dir():
                    self._scenes[d.name] = SceneEntry(d.name, split, d)
        self._frameless: dict[str, frozenset[int]] = {}
        self.holdout = tuple(holdout)
        for name in self.holdout:
            entry = self._scenes.get(name)
            if entry is None or entry.split != "train":
                where = "not in the dataset" if entry is None else f"a {entry.split} scene"
                raise DatasetError(f"validation scene {name!r} is {where}: validation scenes are held out of "
                                   f"{self.root / self.scenes_dir / 'train'}")
            self._scenes[name] = SceneEntry(name, "val", entry.dir)

    def __repr__(self) -> str:
        counts = {s: len(self.scenes(s)) for s in L.SPLITS}
        return f"FloNaDataset({self.root}, {self.scenes_dir}, {counts})"

    def scenes(self, split: str | None = None) -> list[SceneEntry]:
        if split is not None and split not in L.SPLITS:
            raise DatasetError(f"unknown split {split!r}; expected one of {L.SPLITS}")
        return [s for s in self._scenes.values() if split is None or s.split == split]

    def folders(self, splits) -> list[str]:
        """The split folders (``train``, ``val``, ``test``) that hold the scenes of ``splits``."""
        return sorted({entry.dir.parent.name for split in splits for entry in self.scenes(split)})

    def scene(self, name: str) -> SceneEntry:
        if name not in self._scenes:
            raise DatasetError(f"scene {name!r} not in {self.root / self.scenes_dir}")
        return self._scenes[name]

    # --- trajectories and frames -------------------------------------------------------------
    def trajectory_ids(self, name: str, frameless: bool = False) -> list[int]:
        """Ids of the scene's episodes: trajectories with their frames, which is what training, the localizer and
        the frame checks read. ``frameless=True`` adds the trajectories that have no frames (generated worlds
        since format 3: the expert way of every evaluation pair that is never trained on, listed in
        ``scene.json`` under ``trajs_without_frames``; the released data has none)."""
        with os.scandir(self.scene(name).dir) as entries:
            ids = sorted(int(m.group(1)) for d in entries if (m := re.fullmatch(r"traj_(\d+)", d.name)) and d.is_dir())
        if frameless:
            return ids
        without = self.frameless_ids(name)
        return [k for k in ids if k not in without]

    def frameless_ids(self, name: str) -> frozenset[int]:
        """Ids of the scene's trajectories without frames (``scene.json``'s ``trajs_without_frames``; none in the
        released data or in worlds of format 2 and older). Never sampled for training: they lie in val and test
        scenes only, and ``trajectory_ids`` leaves them out unless asked."""
        if name not in self._frameless:
            listed = (self.scene_meta(name) or {}).get(L.FRAMELESS_KEY, [])
            try:
                self._frameless[name] = frozenset(int(k) for k in listed)
            except (TypeError, ValueError):
                raise DatasetError(f"{self.scene(name).dir / L.SCENE_META_FILE}: {L.FRAMELESS_KEY} must be a list of "
                                   f"trajectory ids, got {listed!r}") from None
        return self._frameless[name]

    def has_frames(self, name: str, k: int) -> bool:
        return k not in self.frameless_ids(name)

    def trajectory_path(self, name: str, k: int) -> Path:
        return L.traj_file(self.scene(name).dir, k)

    def trajectory(self, name: str, k: int) -> np.ndarray:
        """(T, 4) float64 [x, y, hx, hy] metres, (hx, hy) the look-at point about 6 frames ahead."""
        return read_trajectory(self.trajectory_path(name, k))

    def frame_paths(self, name: str, k: int) -> list[Path]:
        return sorted(L.traj_dir(self.scene(name).dir, k).glob("[0-9]*.png"))

    def frame_path(self, name: str, k: int, i: int) -> Path:
        return L.traj_dir(self.scene(name).dir, k) / L.frame_name(i)

    def frame(self, name: str, k: int, i: int) -> np.ndarray:
        """(R, R, 3) uint8 RGB frame i of trajectory k."""
        return read_image(self.frame_path(name, k, i))

    # --- maps ------------------------------------------------------------------------------------
    @property
    def maps_root(self) -> Path:
        """``<root>/trav_maps``: ``floor_shapes.npy`` and one map folder per floor (layout module)."""
        return L.maps_root(self.root)

    def check_maps_root(self) -> None:
        """Raise DatasetError when the root has no ``trav_maps/`` (naming any folder beside it that has one)."""
        maps = self.maps_root
        if maps.is_dir():
            return
        here = self.root.resolve()
        others = sorted(L.maps_root(p) for p in here.parent.iterdir()
                        if p.is_dir() and p != here and L.maps_root(p).is_dir())
        hint = ""
        if others:
            hint = (f"; maps are kept beside it in {', '.join(map(str, others))}: if they are this dataset's "
                    f"(a copy at another image size), link them with `ln -s {others[0]} {maps}`")
        raise DatasetError(f"no {L.TRAV_MAPS_DIR}/ folder in {self.root} (it holds {L.FLOOR_SHAPES_FILE} and the "
                           f"maps of every floor){hint}")

    def _scene_floor(self, name: str) -> tuple[str, int]:
        try:
            return L.scene_floor(self.scene(name).name)
        except ValueError as exc:
            raise DatasetError(f"{self.scene(name).dir}: {exc}") from None

    def map_dir(self, name: str) -> Path:
        """The map folder of scene ``name``: ``trav_maps/<Scene>`` for floor 0, ``trav_maps/<Scene>_<floor>``
        for floors >= 1 (the released naming; a format-1 world's ``<Scene>_0`` is found too)."""
        self.check_maps_root()
        _, floor = self._scene_floor(name)
        candidates = L.map_dir_candidates(self.root, name)
        for d in candidates:
            if d.is_dir():
                return d
        raise DatasetError(f"no map folder for scene {name} (floor {floor}): expected "
                           + " or ".join(str(d) for d in candidates))

    def map_path(self, name: str) -> Path:
        return self.map_dir(name) / L.MAP_FILE

    def trav_map_path(self, name: str) -> Path:
        """The traversability map of ``name``: ``floor_trav_test_<floor>_modified.png`` as released, or
        ``..._modified_8bit.png`` as the authors' scripts name it."""
        folder = self.map_dir(name)
        names = L.trav_map_names(name)
        for filename in names:
            if (folder / filename).is_file():
                return folder / filename
        raise DatasetError(f"no traversability map for scene {name} in {folder}: expected {' or '.join(names)}")

    def map(self, name: str) -> np.ndarray:
        """(H, W) uint8 floor plan from trav_maps (the official ``map.png``, 1 cm / px), 0 = wall."""
        return read_image(self.map_path(name), grey=True)

    def floor_plan(self, name: str) -> np.ndarray:
        """(H, W) uint8 floor plan the agent is given, on the map grid of ``map_frame``, 0 = wall:
        ``floorplan.png`` where it has the size of ``map.png``, else ``map.png`` (the same floor plan at
        1 cm / px; copies of the data resized for training, such as 96 px ones, keep a smaller floorplan.png)."""
        plan = self.map(name)
        path = self.scene(name).dir / L.FLOOR_PLAN_FILE
        if path.is_file():
            given = read_image(path, grey=True)
            if given.shape == plan.shape:
                return given
        return plan

    def trav_map(self, name: str) -> np.ndarray:
        """(H, W) uint8 traversability map, 0 = obstacle."""
        return read_image(self.trav_map_path(name), grey=True)

    def map_frame(self, name: str) -> MapFrame:
        """Pixel grid of the scene's maps (resolution from scene.json when present, else 1 cm)."""
        meta = self.scene_meta(name) or {}
        h, w = self.map(name).shape
        return MapFrame(h, w, float(meta.get("resolution", DEFAULT_RESOLUTION)))

    @cached_property
    def floor_shapes(self) -> dict[str, int]:
        """{``<Scene>_<floor>``: map side in pixels} from ``trav_maps/floor_shapes.npy``."""
        self.check_maps_root()
        path = L.floor_shapes_path(self.root)
        if not path.is_file():
            raise DatasetError(f"floor shapes not found: {path}")
        try:
            shapes = np.load(path, allow_pickle=True).item()
        except Exception as exc:
            raise DatasetError(f"unreadable floor shapes {path}: {exc}") from None
        if not isinstance(shapes, dict):
            raise DatasetError(f"{path}: expected a pickled dict {{scene: side}}, got {type(shapes).__name__}")
        return {str(k): int(np.max(v)) for k, v in shapes.items()}

    def floor_shape(self, name: str) -> int:
        """Map side in pixels of scene ``name`` (its ``<Scene>_<floor>`` key in ``floor_shapes.npy``)."""
        shapes = self.floor_shapes
        if name not in shapes:
            raise DatasetError(f"no entry for scene {name} in {L.floor_shapes_path(self.root)} (its {len(shapes)} "
                               "keys are <Scene>_<floor> names)")
        return shapes[name]

    # --- generated-data extras (absent from the official data) -----------------------------------
    def _json(self, name: str, filename: str):
        path = self.scene(name).dir / filename
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(f"unreadable JSON {path}: {exc}") from None

    def scene_meta(self, name: str) -> dict | None:
        """Generator metadata (``scene.json``: resolution, camera, scene description) or None."""
        return self._json(name, L.SCENE_META_FILE)

    def recovery_episodes(self, name: str) -> dict[int, dict]:
        """The scene's off-path episodes (``scene.json``; the official data has none): traj id ->
        ``{"goal": [x, y] metres, "frames_to_goal": frames of the whole way from its start to that goal}``."""
        return {int(k): v for k, v in (self.scene_meta(name) or {}).get("recovery_trajs", {}).items()}

    def test_episodes(self, name: str) -> list[dict] | None:
        """Fixed evaluation pairs ``[{traj, start, start_yaw, goal, shortest_path_length, expert_path_length}]``
        or None; pair ``traj`` k has its expert trajectory in ``traj_<k>/traj_<k>.npy`` (format 3; a format-2
        pair without frames carries it as ``expert_path`` instead)."""
        return self._json(name, L.TEST_EPISODES_FILE)
