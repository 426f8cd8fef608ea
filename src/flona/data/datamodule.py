"""``FloNaDataModule``: streams training segments with resampled goals, a fixed validation set."""

from __future__ import annotations

import math
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, IterableDataset, get_worker_info

from flona.data.preflight import preflight
from flona.data.reader import DatasetError, FloNaDataset
from flona.data.segments import SegmentConfig, SegmentSampler


def _rank_and_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


class SegmentStream(IterableDataset):
    """One epoch of samples: each epoch shuffles the episodes, shards them over DDP ranks and loader
    workers, and draws ``segments_per_episode`` random segments of every episode it owns."""

    def __init__(self, root: str | Path, cfg: SegmentConfig, split: str, segments_per_episode: int, seed: int):
        self.root, self.cfg, self.split = Path(root), cfg, split
        self.segments_per_episode, self.seed = segments_per_episode, seed
        self.epoch = 0
        self.sampler = SegmentSampler(FloNaDataset(root), cfg)  # its trajectory cache travels to the workers
        self._episodes = self.sampler.episodes(split)
        if not self._episodes:
            raise DatasetError(f"no {split} episodes longer than {cfg.min_offset} frames in {root}")

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:  # samples per epoch on this rank (for progress bars)
        return math.ceil(len(self._episodes) / _rank_and_world()[1]) * self.segments_per_episode

    def owned_episodes(self, rank: int, world: int, worker: int, workers: int) -> np.ndarray:
        """Indices of the episodes this (rank, loader worker) draws from in the current epoch."""
        order = np.random.default_rng([self.seed, self.epoch]).permutation(len(self._episodes))
        per_rank = math.ceil(len(order) / world)  # wrap around so that every rank gets as many samples
        return np.resize(order, per_rank * world)[rank::world][worker::workers]

    def __iter__(self):
        rank, world = _rank_and_world()
        info = get_worker_info()
        worker, workers = (info.id, info.num_workers) if info else (0, 1)
        mine = self.owned_episodes(rank, world, worker, workers)
        sampler = self.sampler
        draw = np.random.default_rng([self.seed, self.epoch, rank, worker, 1])
        for i in draw.permutation(np.repeat(mine, self.segments_per_episode)):
            scene, k = self._episodes[i]
            t, g = sampler.draw_indices(draw, len(sampler.trajectory(scene, k)))
            yield sampler.sample(scene, k, t, g)


class FixedSegments(Dataset):
    """A fixed, seeded set of samples (validation on held-out scenes)."""

    def __init__(self, root: str | Path, cfg: SegmentConfig, split: str, num_samples: int, seed: int):
        self.sampler = SegmentSampler(FloNaDataset(root), cfg)
        episodes = self.sampler.episodes(split)
        if not episodes:
            raise DatasetError(f"no {split} episodes longer than {cfg.min_offset} frames in {root}")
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
    """Training segments of ``train_split``, a fixed validation set of ``val_split``; with ``check``, both
    splits pass the pre-flight check (``flona.data.preflight``) when the module is built."""

    def __init__(self, root: str, context_size: int = 3, horizon: int = 32, image_size: int = 96,
                 goal_min_offset: int | None = None, goal_max_offset: int | None = None,
                 distance_unit: str = "frames", batch_size: int = 32, num_workers: int = 2,
                 segments_per_episode: int = 8, val_samples: int = 256, train_split: str = "train",
                 val_split: str = "test", seed: int = 0, pin_memory: bool = False, check: bool = True):
        super().__init__()
        for name, value, least in (("batch_size", batch_size, 1), ("num_workers", num_workers, 0),
                                   ("segments_per_episode", segments_per_episode, 1), ("val_samples", val_samples, 1)):
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise ValueError(f"data.{name} must be an integer >= {least}, got {value!r}")
        self.root = Path(root)
        self.cfg = SegmentConfig(context_size, horizon, image_size, goal_min_offset, goal_max_offset, distance_unit)
        self.batch_size, self.num_workers, self.pin_memory = batch_size, num_workers, pin_memory
        self.segments_per_episode, self.val_samples = segments_per_episode, val_samples
        self.train_split, self.val_split, self.seed = train_split, val_split, seed
        self.train_set: SegmentStream | None = None
        self.val_set: FixedSegments | None = None
        if check:
            preflight(self.root, (train_split, val_split))

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is None:
            self.train_set = SegmentStream(self.root, self.cfg, self.train_split, self.segments_per_episode, self.seed)
            self.val_set = FixedSegments(self.root, self.cfg, self.val_split, self.val_samples, self.seed + 1)

    def _loader(self, dataset, **kwargs) -> DataLoader:
        return DataLoader(dataset, batch_size=self.batch_size, num_workers=self.num_workers,
                          pin_memory=self.pin_memory, persistent_workers=False, **kwargs)

    def train_dataloader(self) -> DataLoader:
        if self.trainer is not None:
            self.train_set.set_epoch(self.trainer.current_epoch)
        return self._loader(self.train_set)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)
