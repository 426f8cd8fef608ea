"""``FloNaDataModule``: streams training segments with resampled goals, a fixed validation set."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, IterableDataset, get_worker_info

from flona.config import to_dataclass
from flona.data.inputs import InputConfig
from flona.data.preflight import preflight
from flona.data.reader import DatasetError, FloNaDataset
from flona.data.segments import SegmentConfig, SegmentSampler
from flona.data.splits import AUTO, check_training_splits, validation_holdout


def _rank_and_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


class SegmentStream(IterableDataset):
    """One epoch of samples: each epoch shuffles the episodes, shards them over DDP ranks and loader
    workers, and draws ``segments_per_episode`` random segments of every expert episode it owns; off-path
    episodes share ``recovery_share`` of the epoch's samples between them."""

    def __init__(self, dataset: FloNaDataset, cfg: SegmentConfig, split: str, segments_per_episode: int, seed: int):
        self.root, self.cfg, self.split = dataset.root, cfg, split
        self.segments_per_episode, self.seed = segments_per_episode, seed
        self.epoch = 0
        self.sampler = SegmentSampler(dataset, cfg)  # its trajectory cache travels to the workers
        self.episode_keys = self.sampler.episodes(split)
        if not self.episode_keys:
            raise DatasetError(f"no {split} episodes longer than {cfg.min_offset} frames in {self.root}")

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def segment_counts(self) -> np.ndarray:
        """(episodes,) samples of each episode in the current epoch (off-path ones rounded at random)."""
        off = np.array([key in self.sampler.recovery for key in self.episode_keys])
        counts = np.full(len(off), self.segments_per_episode, np.int64)
        share = self.cfg.recovery_share
        if off.any() and (~off).any():
            per = self.segments_per_episode * (~off).sum() * share / (1.0 - share) / off.sum()
            rng = np.random.default_rng([self.seed, self.epoch, 2])
            counts[off] = np.floor(per + rng.random(off.sum())).astype(np.int64)
        return counts

    def __len__(self) -> int:  # samples per epoch on this rank (for progress bars)
        return math.ceil(int(self.segment_counts().sum()) / _rank_and_world()[1])

    def owned_episodes(self, rank: int, world: int, worker: int, workers: int) -> np.ndarray:
        """Indices of the episodes this (rank, loader worker) draws from in the current epoch."""
        order = np.random.default_rng([self.seed, self.epoch]).permutation(len(self.episode_keys))
        per_rank = math.ceil(len(order) / world)  # wrap around so that every rank gets as many samples
        return np.resize(order, per_rank * world)[rank::world][worker::workers]

    def __iter__(self):
        rank, world = _rank_and_world()
        info = get_worker_info()
        worker, workers = (info.id, info.num_workers) if info else (0, 1)
        mine = self.owned_episodes(rank, world, worker, workers)
        sampler = self.sampler
        draw = np.random.default_rng([self.seed, self.epoch, rank, worker, 1])
        for i in draw.permutation(np.repeat(mine, self.segment_counts()[mine])):
            scene, k = self.episode_keys[i]
            t, g = sampler.draw_indices(draw, len(sampler.trajectory(scene, k)), sampler.recovery.get((scene, k)))
            yield sampler.sample(scene, k, t, g, pose_offset=sampler.pose_offset(draw))


class FixedSegments(Dataset):
    """A fixed, seeded set of samples (validation on held-out scenes)."""

    def __init__(self, dataset: FloNaDataset, cfg: SegmentConfig, split: str, num_samples: int, seed: int):
        cfg = dataclasses.replace(cfg, recovery_episodes=False, pose_noise_std=0.0)  # validation: expert, true pose
        self.sampler = SegmentSampler(dataset, cfg)
        episodes = self.sampler.episodes(split)
        if not episodes:
            raise DatasetError(f"no {split} episodes longer than {cfg.min_offset} frames in {dataset.root}")
        rng = np.random.default_rng(seed)
        self.items = []
        for _ in range(num_samples):
            scene, k = episodes[int(rng.integers(len(episodes)))]
            self.items.append((scene, k, *self.sampler.draw_indices(rng, len(self.sampler.trajectory(scene, k)))))

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.sampler.sample(*self.items[i])


class FloNaDataModule(L.LightningDataModule):
    """Training segments of ``train_split``, a fixed validation set of ``val_split`` (never ``test``; on data
    without a val split, ``val_scenes`` train scenes held out, ``flona.data.splits``); with ``check``, both
    splits pass the pre-flight check (``flona.data.preflight``) when the module is built."""

    def __init__(self, root: str, context_size: int = 3, horizon: int = 32, image_size: int = 96,
                 goal_min_offset: int | None = None, goal_max_offset: int | None = None,
                 distance_unit: str = "frames", recovery_episodes: bool = False, recovery_share: float = 0.25,
                 recovery_start_prob: float = 0.5, pose_noise_std: float = 0.0, obstacle_columns: int = 0,
                 inputs: dict | None = None, batch_size: int = 32, num_workers: int = 2,
                 segments_per_episode: int = 8, val_samples: int = 256, train_split: str = "train",
                 val_split: str = "val", val_scenes: str | int | list[str] = AUTO, val_scenes_seed: int = 0,
                 seed: int = 0, pin_memory: bool = False, check: bool = True):
        super().__init__()
        check_training_splits(train_split, val_split)
        for name, value, least in (("batch_size", batch_size, 1), ("num_workers", num_workers, 0),
                                   ("segments_per_episode", segments_per_episode, 1), ("val_samples", val_samples, 1)):
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise ValueError(f"data.{name} must be an integer >= {least}, got {value!r}")
        self.root = Path(root)
        self.cfg = SegmentConfig(context_size, horizon, image_size, goal_min_offset, goal_max_offset, distance_unit,
                                 recovery_episodes, recovery_share, recovery_start_prob,
                                 to_dataclass(InputConfig, inputs or {}, "model.inputs"), pose_noise_std,
                                 obstacle_columns)
        self.batch_size, self.num_workers, self.pin_memory = batch_size, num_workers, pin_memory
        self.segments_per_episode, self.val_samples = segments_per_episode, val_samples
        self.train_split, self.val_split, self.seed = train_split, val_split, seed
        self.train_set: SegmentStream | None = None
        self.val_set: FixedSegments | None = None
        self.dataset = FloNaDataset(self.root, holdout=validation_holdout(self.root, val_scenes, val_scenes_seed))
        if check:
            preflight(self.root, self.dataset.folders((train_split, val_split)))

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is None:
            self.train_set = SegmentStream(self.dataset, self.cfg, self.train_split, self.segments_per_episode,
                                           self.seed)
            self.val_set = FixedSegments(self.dataset, self.cfg, self.val_split, self.val_samples, self.seed + 1)

    def training_labels(self, num_samples: int = 4096) -> dict[str, torch.Tensor]:
        """Samples drawn as training draws them, without images (to fit the action normaliser): the labels
        (``waypoints`` (N, H_p, 2) robot-frame metres, ``distance``) and the pose, goal and route inputs."""
        self.setup()
        stream = self.train_set
        s = stream.sampler
        rng = np.random.default_rng([self.seed, 7])
        out = []
        for i in rng.integers(0, len(stream.episode_keys), num_samples):
            scene, k = stream.episode_keys[i]
            t, g = s.draw_indices(rng, len(s.trajectory(scene, k)), s.recovery.get((scene, k)))
            out.append(s.sample(scene, k, t, g, images=False, pose_offset=s.pose_offset(rng)))
        return {key: torch.from_numpy(np.stack([o[key] for o in out])) for key in out[0]}

    def _loader(self, dataset, **kwargs) -> DataLoader:
        return DataLoader(dataset, batch_size=self.batch_size, num_workers=self.num_workers,
                          pin_memory=self.pin_memory, persistent_workers=False, **kwargs)

    def train_dataloader(self) -> DataLoader:
        if self.trainer is not None:
            self.train_set.set_epoch(self.trainer.current_epoch)
        return self._loader(self.train_set)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)
