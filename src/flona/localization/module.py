"""The F3Loc-style localizer as a LightningModule: trains the column-depth network and localizes frames.

Batches (from ``LocalizerDataModule``): ``image`` (B, 3, S, S) float32 normalised frames, ``depth`` (B, N)
float32 floor-plan depth labels in metres, ``pose`` (B, 3) [x, y, yaw] (metres, radians), ``scene`` (B,)
scene names, ``fov`` (B,) horizontal fov in degrees.
"""

from __future__ import annotations

from collections.abc import Sequence

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F

from flona.localization.depth import DepthBins
from flona.localization.filter import HistogramFilter, TableMatcher, calibrated_temperature
from flona.localization.metrics import recall
from flona.localization.network import ColumnDepthNet
from flona.localization.table import RayTable
from flona.lr_schedules import check_lr_schedule, with_lr_schedule
from flona.networks.modes import evaluation_mode

MATCHINGS = ("l1", "bins")


class F3LocLocalizer(L.LightningModule):
    """Column-depth network + loss L1 + ``cosine_weight`` x (1 - cosine similarity) + ``bin_weight`` x the
    bins' cross-entropy against the label split between its two nearest bins (a likelihood over depth, not
    only its expectation; 0: off, F3Loc's loss) + table matching. Obstacle sensors: the L1 of columns that see
    what the floor plan leaves out weighs ``1 + obstacle_weight`` (``depth_loss``).

    Network: ``backbone`` ... ``dropout`` (see ``ColumnDepthNet``); depth bins: ``num_bins`` uniform in
    d^``bin_exponent`` on [``d_min``, ``d_max``] metres; optimiser: Adam(``lr``, ``weight_decay``) with the
    learning rate ``lr_schedule`` (constant, F3Loc's, or cosine: decayed to ``min_lr_ratio`` x lr by the end);
    matching: ``fov`` (degrees, used when a batch or call gives none), ``ray_spacing`` (degrees),
    ``num_rays`` (None: as many as the fov covers), ``matching`` (``l1``: the expected depths' ray L1 in
    metres, F3Loc's; ``bins``: the negative log-likelihood of the table's depths under each column's bin
    distribution, per-column uncertainty; ``observations`` gives what the matcher reads), ``temperature``
    (lambda of exp(-cost / lambda));
    validation localizes up to ``val_localize_frames`` frames per epoch (0 disables the recall metrics) and,
    with ``calibrate_temperature``, replaces ``temperature`` by the value that best predicts their true
    poses (``val/temperature``; the checkpoint's hyperparameters carry it to every later use).
    """

    def __init__(self, backbone: str = "resnet50", pretrained: bool = False, features_only: bool = True,
                 feature_index: int = -1, num_columns: int = 40, num_bins: int = 128, d_min: float = 0.1,
                 d_max: float = 15.0, bin_exponent: float = -0.2, embed_dim: int = 128, num_heads: int = 8,
                 dropout: float = 0.0, lr: float = 1e-3, weight_decay: float = 0.0, lr_schedule: str = "constant",
                 min_lr_ratio: float = 0.0, cosine_weight: float = 20.0, bin_weight: float = 0.0,
                 obstacle_weight: float = 0.0, obstacle_margin: float = 0.1,
                 fov: float = 45.0, ray_spacing: float = 10.0, num_rays: int | None = None, matching: str = "l1",
                 temperature: float = 40.0, val_localize_frames: int = 256, calibrate_temperature: bool = False):
        super().__init__()
        self.save_hyperparameters()
        self.net = ColumnDepthNet(backbone, pretrained, features_only, feature_index, num_columns, num_bins,
                                  embed_dim, num_heads, dropout)
        self.bins = DepthBins(num_bins, d_min, d_max, bin_exponent)
        if not temperature > 0:
            raise ValueError(f"model.temperature must be positive, got {temperature}")
        if matching not in MATCHINGS:
            raise ValueError(f"model.matching must be one of {MATCHINGS}, got {matching!r}")
        if not bin_weight >= 0:
            raise ValueError(f"model.bin_weight must be >= 0, got {bin_weight}")
        if not obstacle_weight >= 0 or not obstacle_margin >= 0:
            raise ValueError(f"model.obstacle_weight and model.obstacle_margin must be >= 0, got {obstacle_weight}, "
                             f"{obstacle_margin}")
        check_lr_schedule(lr_schedule, "model.lr_schedule")
        self._val_pred: list[np.ndarray] = []
        self._val_gt: list[np.ndarray] = []
        self._val_nll: list[np.ndarray] = []

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) -> (B, N, K) depth-bin logits."""
        return self.net(images)

    def predict_depth(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) -> (B, N) expected floor-plan depth per column, metres (in the current mode)."""
        return self.bins.expectation(self.net(images))

    def depth_loss(self, logits: torch.Tensor, target: torch.Tensor,
                   plan_depth: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Loss terms of (B, N, K) depth-bin logits against (B, N) target depths (metres). ``plan_depth``
        (B, N) metres, the floor plan's depth of the same columns (obstacle-sensor data): the columns whose
        target is more than ``obstacle_margin`` nearer see what the plan leaves out; their L1 weighs
        ``1 + obstacle_weight`` (they are a few per cent of the columns, and the ones an obstacle sensor is
        for) and is logged as ``obstacle_l1``."""
        h = self.hparams
        pred = self.bins.expectation(logits)
        if pred.shape != target.shape:
            raise ValueError(f"predicted depths {tuple(pred.shape)} and labels {tuple(target.shape)} differ")
        error = (pred - target).abs()
        l1 = fit = error.mean()
        terms = {}
        if plan_depth is not None:
            obstacle = target < plan_depth - h.obstacle_margin
            weight = 1 + h.obstacle_weight * obstacle.float()
            fit = (weight * error).sum() / weight.sum()
            terms["obstacle_l1"] = error[obstacle].mean() if obstacle.any() else error.new_zeros(())
        elif h.obstacle_weight > 0:
            raise ValueError("model.obstacle_weight > 0 needs the floor plan's depths beside the labels: train on "
                             "data.depth_map=traversability (+experiment=obstacle_depth)")
        cosine = F.cosine_similarity(pred, target, dim=-1).mean()
        terms.update(loss=fit + h.cosine_weight * (1 - cosine), depth_l1=l1, cosine=cosine)
        if self.hparams.bin_weight > 0:
            nll = -(self.bins.soft_labels(target) * torch.log_softmax(logits, -1)).sum(-1).mean()
            terms.update(loss=terms["loss"] + self.hparams.bin_weight * nll, bin_nll=nll)
        return terms

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        terms = self.depth_loss(self(batch["image"]), batch["depth"], batch.get("plan_depth"))
        for name, value in terms.items():
            self.log(f"train/{name}", value, prog_bar=name == "loss", batch_size=len(batch["depth"]))
        return terms["loss"]

    def on_validation_epoch_start(self) -> None:
        self._val_pred, self._val_gt, self._val_nll = [], [], []

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        logits = self(batch["image"])  # Lightning runs validation in eval mode, without grad
        probs = torch.softmax(logits, dim=-1)
        pred = self.bins.mean_of(probs)
        terms = self.depth_loss(logits, batch["depth"], batch.get("plan_depth"))
        for name, value in terms.items():
            self.log(f"val/{name}", value, prog_bar=name == "depth_l1", batch_size=len(pred), sync_dist=True)
        tables = self._table_source()
        room = self.hparams.val_localize_frames - sum(len(p) for p in self._val_pred)
        if tables is None or room <= 0:
            return
        n = min(room, len(pred))
        fovs = self._fovs(batch.get("fov"), len(pred))
        seen = self.observations(probs[:n])
        truth = batch["pose"][:n].double().cpu().numpy()
        matchers = [self.matcher(tables(batch["scene"][i]), fovs[i]) for i in range(n)]
        self._val_pred.append(np.stack([m.localize(d) for m, d in zip(matchers, seen)]))
        self._val_gt.append(truth)
        if self.hparams.calibrate_temperature:
            nll = [m.nll_per_temperature(d, p) for m, d, p in zip(matchers, seen, truth)]
            self._val_nll += [v for v in nll if v is not None]

    def on_validation_epoch_end(self) -> None:
        if not self._val_pred:
            return
        scores = recall(np.concatenate(self._val_pred), np.concatenate(self._val_gt))
        for name, value in scores.items():
            self.log(f"val/{name}", value, sync_dist=True)
        if self._val_nll and not self.trainer.sanity_checking:
            self.hparams.temperature = calibrated_temperature(np.stack(self._val_nll))
            self.log("val/temperature", self.hparams.temperature)
        self._val_pred, self._val_gt, self._val_nll = [], [], []

    def configure_optimizers(self):
        h = self.hparams
        optimizer = torch.optim.Adam(self.parameters(), lr=h.lr, weight_decay=h.weight_decay)
        return with_lr_schedule(optimizer, self, h.lr_schedule, min_lr_ratio=h.min_lr_ratio,
                                key="model.lr_schedule")

    def localize(self, images: torch.Tensor, tables: RayTable | Sequence[RayTable],
                 fov: float | Sequence[float] | None = None) -> np.ndarray:
        """Single-frame poses (B, 3) [x, y, yaw] of frames (B, 3, S, S) on their scenes' ray tables (one
        table for all or one per frame); ``fov`` degrees per frame or for all (default: the config's).
        The network runs in eval mode without gradients; its previous mode is restored afterwards."""
        seen = self.observations_eval(images)
        tables = [tables] * len(seen) if isinstance(tables, RayTable) else list(tables)
        if len(tables) != len(seen):
            raise ValueError(f"got {len(tables)} tables for {len(seen)} frames")
        fovs = self._fovs(fov, len(seen))
        return np.stack([self.matcher(t, f).localize(d) for t, f, d in zip(tables, fovs, seen)])

    def observations(self, probs: torch.Tensor) -> np.ndarray:
        """(B, N, K) column depth-bin probabilities -> what ``matcher`` reads of each frame: (B, N) expected
        depths in metres (``matching=l1``) or the (B, N, K) probabilities themselves (``matching=bins``)."""
        seen = probs if self.hparams.matching == "bins" else self.bins.mean_of(probs)
        return seen.detach().float().cpu().numpy()

    def observations_eval(self, images: torch.Tensor) -> np.ndarray:
        """(B, 3, S, S) frames -> ``observations`` of them (eval mode, no gradients, mode restored)."""
        if self.hparams.matching == "bins":
            return self.observations(self.column_bins_eval(images))
        return self.predict_depths_eval(images).float().cpu().numpy()

    def predict_depths_eval(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) -> (B, N) metres, with the network in eval mode and no gradients (mode restored)."""
        with evaluation_mode(self.net, inference=False):
            return self.predict_depth(images.to(self.device))

    def column_depths_eval(self, images: torch.Tensor, quantile: float | None = None) -> torch.Tensor:
        """(B, 3, S, S) -> (B, N) metres: ``predict_depths_eval``, or with ``quantile`` each column's depth at
        that quantile of its bin distribution (eval mode, no gradients, mode restored)."""
        if quantile is None:
            return self.predict_depths_eval(images)
        return self.bins.quantile_of(self.column_bins_eval(images), quantile)

    def column_bins_eval(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) -> (B, N, K) each column's depth-bin probabilities (eval mode, no gradients)."""
        with evaluation_mode(self.net, inference=False):
            return torch.softmax(self.net(images.to(self.device)), dim=-1)

    def matcher(self, table: RayTable, fov: float | None = None, temperature: float | None = None) -> TableMatcher:
        """A matcher of this model's ``observations`` (and of exact depths) against ``table`` (``fov`` degrees
        and likelihood ``temperature``, defaults the config's)."""
        h = self.hparams
        return TableMatcher(table, h.fov if fov is None else fov, h.num_columns, h.ray_spacing, h.num_rays,
                            h.temperature if temperature is None else temperature, bin_edges=self.bins.edges)

    def histogram_filter(self, table: RayTable, fov: float | None = None, sigma_xy: float = 0.1,
                         sigma_theta: float = 0.1, temperature: float | None = None) -> HistogramFilter:
        """A sequential filter on ``table`` for this model's frames: feed it ``observations_eval`` rows."""
        return HistogramFilter(self.matcher(table, fov, temperature), sigma_xy, sigma_theta)

    def _fovs(self, fov, n: int) -> list[float]:
        if fov is None:
            return [float(self.hparams.fov)] * n
        if isinstance(fov, torch.Tensor):
            fov = fov.detach().cpu().numpy()
        values = np.broadcast_to(np.asarray(fov, dtype=np.float64), (n,))
        return [float(v) for v in values]

    def _table_source(self):
        """The datamodule's ``ray_table(scene_name)`` when training with one that provides it."""
        try:
            datamodule = getattr(self.trainer, "datamodule", None)
        except RuntimeError:  # not attached to a trainer
            return None
        return getattr(datamodule, "ray_table", None)
