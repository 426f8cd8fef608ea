"""Training data of the localizer: single frames with floor-plan depth labels computed on the fly.

Each sample is a dict: ``image`` (3, S, S) float32 (``prepare_image(square="crop")``), ``depth`` (N,)
float32 metres (depth of N columns from the ground-truth pose: to the floor-plan walls, or with
``depth_map="traversability"`` to the nearest obstacle, furniture included, the labels of an obstacle
sensor, which then also gets ``plan_depth`` (N,), the same columns' depth to the floor plan's walls: where
``depth`` is nearer, the column sees what the plan leaves out), ``pose`` (3,) float32
[x, y, yaw] (metres, radians; yaw = atan2(hy - y, hx - x)), ``fov`` () float32 degrees, ``scene`` str.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, RandomSampler

from flona.data.episodes import trajectory_yaws
from flona.data.preflight import preflight
from flona.data.reader import DatasetError, FloNaDataset
from flona.data.splits import AUTO, check_training_splits, validation_holdout
from flona.data.transforms import prepare_image
from flona.localization.close_views import close_view_poses, render_views
from flona.localization.depth import floorplan_depths
from flona.planning.raycast import RayCaster
from flona.localization.table import RayTable, load_or_build_table

DEPTH_MAPS = ("floor_plan", "traversability")  # what the depth labels are cast on


class LocalizerFrames(Dataset):
    """Frames of the ``split`` scenes of the dataset at ``root`` (every ``frame_stride``-th frame, in an order
    drawn with ``seed``; the first ``max_frames`` of them when set). ``fov``: horizontal fov in degrees used
    where a scene has no metadata (the official data); generated scenes use their camera's fov (square
    frames, so horizontal = vertical). ``augment``: random colour gains and horizontal mirroring (the depth
    columns reversed with the image: a mirrored room is as consistent as the real one)."""

    def __init__(self, root: str | Path | FloNaDataset, split: str = "train", image_size: int = 224, columns: int = 40,
                 fov: float | None = None, d_min: float = 0.1, d_max: float = 15.0, frame_stride: int = 1,
                 max_frames: int | None = None, seed: int = 0, augment: bool = False,
                 depth_map: str = "floor_plan", close_views: int = 0,
                 close_view_distance: tuple[float, float] = (0.18, 1.0)):
        if frame_stride < 1:
            raise ValueError(f"frame_stride must be at least 1, got {frame_stride}")
        if depth_map not in DEPTH_MAPS:
            raise ValueError(f"data.depth_map must be one of {list(DEPTH_MAPS)}, got {depth_map!r}")
        self.depth_map = depth_map
        self.augment = bool(augment)
        self.reader = root if isinstance(root, FloNaDataset) else FloNaDataset(root)
        self.split, self.image_size, self.columns = split, int(image_size), int(columns)
        self.d_min, self.d_max = float(d_min), float(d_max)
        self.fovs: dict[str, float] = {}
        index, poses = [], []
        for entry in self.reader.scenes(split):
            self.fovs[entry.name] = self._scene_fov(entry.name, fov)
            for k in self.reader.trajectory_ids(entry.name):
                traj = self.reader.trajectory(entry.name, k)
                frames = np.arange(0, len(traj), frame_stride)
                index += [(entry.name, k, int(i)) for i in frames]
                poses.append(np.column_stack([traj[frames, :2], trajectory_yaws(traj)[frames]]))
        self.close_images = np.zeros((0, 1, 1, 3), np.uint8)  # (V, R, R, 3): the close views' frames
        if close_views > 0:
            index, poses = self._add_close_views(index, poses, int(close_views), close_view_distance, seed)
        if not index:
            raise DatasetError(f"no {split} frames in {self.reader.root}")
        # a fixed random order, so that any prefix (validation localizes the first frames) spans the scenes
        keep = np.random.default_rng(seed).permutation(len(index))[:max_frames]
        self.poses = np.concatenate(poses).astype(np.float32)[keep]  # (M, 3)
        self.index = [index[i] for i in keep]
        self._casters: dict[tuple[str, str], RayCaster] = {}

    def _add_close_views(self, index: list, poses: list, per_scene: int, distance, seed: int) -> tuple[list, list]:
        """The index and pose lists with ``per_scene`` close views of every scene appended (trajectory id -1)."""
        from tqdm.auto import tqdm

        chunks, rendered = [], 0
        for s, entry in enumerate(tqdm(self.reader.scenes(self.split), desc=f"close views ({self.split})")):
            meta = self.reader.scene_meta(entry.name)
            if meta is None or "scene" not in meta:
                raise DatasetError(f"{self.reader.root}: scene {entry.name} has no scene.json with its scene, so no "
                                   "close views can be rendered (official data): set data.close_views=0")
            rng = np.random.default_rng([seed, s])
            view_poses = close_view_poses(self.reader.trav_map(entry.name), self.reader.floor_plan(entry.name),
                                          self.reader.map_frame(entry.name), per_scene, distance,
                                          self.fovs[entry.name], rng)
            chunks.append(render_views(meta["scene"], meta["camera"], view_poses))
            index += [(entry.name, -1, rendered + j) for j in range(len(view_poses))]
            rendered += len(view_poses)
            poses.append(view_poses)
        self.close_images = np.concatenate(chunks)
        return index, poses

    def _scene_fov(self, name: str, fallback: float | None) -> float:
        meta = self.reader.scene_meta(name)
        if meta is not None and "camera" in meta:
            return float(meta["camera"]["fov"])
        if fallback is None:
            raise ValueError(f"scene {name} has no camera metadata: set the localizer data's fov (degrees)")
        return float(fallback)

    def caster(self, name: str, depth_map: str | None = None) -> RayCaster:
        """The ray caster of scene ``name`` on ``depth_map`` (default: the labels'; built once per process),
        reaching d_max at the image edges."""
        depth_map = depth_map or self.depth_map
        if (name, depth_map) not in self._casters:
            reach = self.d_max / np.cos(np.radians(self.fovs[name]) / 2) + 0.1
            walls = self.reader.floor_plan(name) if depth_map == "floor_plan" else self.reader.trav_map(name)
            self._casters[name, depth_map] = RayCaster(walls, self.reader.map_frame(name), reach)
        return self._casters[name, depth_map]

    def _depths(self, name: str, pose: np.ndarray, depth_map: str) -> np.ndarray:
        return floorplan_depths(self.caster(name, depth_map), pose[None].astype(np.float64), self.columns,
                                self.fovs[name], self.d_min, self.d_max)[0]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        name, k, frame = self.index[i]
        pose = self.poses[i]
        frame_rgb = self.close_images[frame] if k < 0 else self.reader.frame(name, k, frame)
        depths = {"depth": self._depths(name, pose, self.depth_map)}
        if self.depth_map == "traversability":
            depths["plan_depth"] = self._depths(name, pose, "floor_plan")
        if self.augment:
            frame_rgb, depths = self._augmented(frame_rgb, depths)
        image = prepare_image(frame_rgb, self.image_size, square="crop")
        return {"image": torch.from_numpy(image), **{k: torch.from_numpy(v) for k, v in depths.items()},
                "pose": torch.from_numpy(pose), "fov": torch.tensor(self.fovs[name], dtype=torch.float32),
                "scene": name}

    @staticmethod
    def _augmented(frame: np.ndarray, depths: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Colour gains of 0.7-1.3 per channel (and 0.8-1.2 overall), then a mirror half the time (the (N,)
        column depths reversed with it)."""
        g = torch.rand(5)  # torch's generator: seeded per worker by the loader, so runs repeat
        gains = (0.7 + 0.6 * g[:3].numpy()) * (0.8 + 0.4 * float(g[3]))
        frame = np.clip(frame.astype(np.float32) * gains, 0, 255).astype(np.uint8)
        if g[4] < 0.5:
            frame, depths = frame[:, ::-1], {k: v[::-1] for k, v in depths.items()}
        return np.ascontiguousarray(frame), {k: np.ascontiguousarray(v) for k, v in depths.items()}


class LocalizerDataModule(L.LightningDataModule):
    """Train frames from ``train_split``, validation frames from ``val_split`` (at most ``max_val_frames``,
    fixed by ``seed``; never ``test``: on data without a val split, ``val_scenes`` train scenes held out,
    ``flona.data.splits``); ``ray_table(name)`` gives the scene's ray table (cached in ``table_cache_dir``
    when set; ``table_interior_only`` skips cells outside the building) for the localizer's validation
    recall. ``frames_per_epoch``: each training epoch a new seeded draw of that many frames (None: all of
    them), so that short runs see many frames once rather than a few many times; ``augment``: training
    frames augmented, ``close_views`` per training scene added (``LocalizerFrames``). With ``check``, both
    splits pass the pre-flight check (``flona.data.preflight``) when the module is built."""

    def __init__(self, root: str | Path, image_size: int = 224, batch_size: int = 32, num_workers: int = 2,
                 columns: int = 40, fov: float | None = None, d_min: float = 0.1, d_max: float = 15.0,
                 train_split: str = "train", val_split: str = "val", val_scenes: str | int | list[str] = AUTO,
                 val_scenes_seed: int = 0, frame_stride: int = 1,
                 max_train_frames: int | None = None, max_val_frames: int | None = 512, seed: int = 0,
                 table_cache_dir: str | Path | None = None, table_cell: float = 0.1, table_orientations: int = 36,
                 table_max_range: float = 10.0, table_interior_only: bool = False, pin_memory: bool = False,
                 check: bool = True, frames_per_epoch: int | None = None, augment: bool = False,
                 depth_map: str = "floor_plan", close_views: int = 0,
                 close_view_distance: tuple[float, float] = (0.18, 1.0)):
        super().__init__()
        close_view_distance = [float(d) for d in close_view_distance]  # plain floats: checkpoints load safely
        self.save_hyperparameters()
        check_training_splits(train_split, val_split)
        if frames_per_epoch is not None and int(frames_per_epoch) < 1:
            raise ValueError(f"data.frames_per_epoch must be at least 1 or null, got {frames_per_epoch}")
        self.train_set: LocalizerFrames | None = None
        self.val_set: LocalizerFrames | None = None
        self._tables: dict[str, RayTable] = {}
        self.dataset = FloNaDataset(root, holdout=validation_holdout(root, val_scenes, val_scenes_seed))
        if check:
            preflight(root, self.dataset.folders((train_split, val_split)))

    def _frames(self, split: str, max_frames: int | None, augment: bool = False,
                close_views: int = 0) -> LocalizerFrames:
        h = self.hparams
        return LocalizerFrames(self.dataset, split, h.image_size, h.columns, h.fov, h.d_min, h.d_max, h.frame_stride,
                               max_frames, h.seed, augment, h.depth_map, close_views, tuple(h.close_view_distance))

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit") and self.train_set is None:
            self.train_set = self._frames(self.hparams.train_split, self.hparams.max_train_frames,
                                          self.hparams.augment, self.hparams.close_views)
        if stage in (None, "fit", "validate") and self.val_set is None:
            self.val_set = self._frames(self.hparams.val_split, self.hparams.max_val_frames)

    def _epoch(self) -> int:
        return int(self.trainer.current_epoch) if self.trainer is not None else 0

    def _loader(self, dataset: Dataset, shuffle: bool) -> DataLoader:
        h = self.hparams
        # seeded per epoch, so loaders rebuilt every epoch still draw a new order (and runs repeat)
        generator = torch.Generator().manual_seed(int(h.seed) * 100_003 + self._epoch()) if shuffle else None
        sampler = None
        if shuffle and h.frames_per_epoch is not None:  # a new draw every epoch (the loader is rebuilt)
            sampler = RandomSampler(dataset, num_samples=min(int(h.frames_per_epoch), len(dataset)),
                                    generator=generator)
        return DataLoader(dataset, batch_size=h.batch_size, shuffle=shuffle and sampler is None, sampler=sampler,
                          generator=generator if sampler is None else None, num_workers=h.num_workers,
                          pin_memory=h.pin_memory, persistent_workers=h.num_workers > 0)

    def train_dataloader(self) -> DataLoader:
        self.setup("fit")
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        self.setup("validate")
        return self._loader(self.val_set, shuffle=False)

    def ray_table(self, name: str) -> RayTable:
        """The ray table of scene ``name`` (built once, then read from the cache dir)."""
        if name not in self._tables:
            h = self.hparams
            reader = self.dataset
            self._tables[name] = load_or_build_table(reader.floor_plan(name), reader.map_frame(name),
                                                     h.table_cache_dir, name, h.table_cell,
                                                     h.table_orientations, h.table_max_range,
                                                     interior_only=h.table_interior_only)
        return self._tables[name]
