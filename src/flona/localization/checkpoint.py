"""Loading a trained localizer with what its training recorded: the frame size and the ray-table settings.

A Lightning checkpoint of ``F3LocLocalizer`` holds the model's hyper-parameters and, when it was trained
with ``LocalizerDataModule``, the data's (``image_size``, ``table_*``): users of a checkpoint take those
as defaults so that frames and tables match the training.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flona.checkpoints import read_checkpoint
from flona.localization.module import F3LocLocalizer
from flona.localization.table import RayTable, load_or_build_table
from flona.map_frame import MapFrame


@dataclass(frozen=True)
class TableSpec:
    """Ray-table settings: grid ``cell`` metres, ``orientations`` per cell, ``max_range`` metres,
    ``interior_only`` (skip cells outside the outer walls). Defaults: F3Loc's."""

    cell: float = 0.1
    orientations: int = 36
    max_range: float = 10.0
    interior_only: bool = False

    @classmethod
    def from_data_hparams(cls, data: dict) -> "TableSpec":
        """The settings of a ``LocalizerDataModule``'s hyper-parameters (``table_*``; missing ones: defaults)."""
        d = cls()
        return cls(float(data.get("table_cell", d.cell)), int(data.get("table_orientations", d.orientations)),
                   float(data.get("table_max_range", d.max_range)),
                   bool(data.get("table_interior_only", d.interior_only)))

    def table(self, floor_plan: np.ndarray, frame: MapFrame, cache_dir: str | Path | None, name: str) -> RayTable:
        """The table of scene ``name`` (cached in ``cache_dir`` when set)."""
        return load_or_build_table(floor_plan, frame, cache_dir, name, self.cell, self.orientations,
                                   self.max_range, interior_only=self.interior_only)


@dataclass
class TrainedLocalizer:
    """A loaded localizer (eval mode, on its device) and its training data's settings."""

    model: F3LocLocalizer
    image_size: int | None  # side of the square training frames; None if the checkpoint does not say
    table: TableSpec
    depth_map: str = "floor_plan"  # what its depth labels were cast on (data.depth_map): floor_plan | traversability


def load_localizer(path: str | Path | None, device: str | torch.device = "cpu",
                   key: str = "checkpoint") -> TrainedLocalizer:
    """Load an ``F3LocLocalizer`` Lightning checkpoint onto ``device``. ``key``: the config key that named
    ``path``, for the error messages (a ``CheckpointError`` if it is missing, unreadable or of another
    kind). Backbone weights are never downloaded (the checkpoint holds them)."""
    ckpt = read_checkpoint(path, "localizer", key)
    model = F3LocLocalizer(**{**ckpt["hyper_parameters"], "pretrained": False})
    model.load_state_dict(ckpt["state_dict"])
    model.to(device).eval()
    data = ckpt.get("datamodule_hyper_parameters") or {}
    size = data.get("image_size")
    return TrainedLocalizer(model, None if size is None else int(size), TableSpec.from_data_hparams(data),
                            depth_map_of(ckpt))


def depth_map_of(ckpt: dict) -> str:
    """What a localizer checkpoint's depth labels were cast on (``data.depth_map``): floor_plan | traversability."""
    return str((ckpt.get("datamodule_hyper_parameters") or {}).get("depth_map", "floor_plan"))
