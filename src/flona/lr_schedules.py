"""Learning-rate schedules shared by the LightningModules that train (``configure_optimizers`` returns one)."""

from __future__ import annotations

import math

import lightning as L
import torch

LR_SCHEDULES = ("constant", "cosine")


def check_lr_schedule(name: str, key: str) -> None:
    """Refuses a schedule ``name`` that is not one of ``LR_SCHEDULES``; ``key`` names the setting."""
    if name not in LR_SCHEDULES:
        raise ValueError(f"{key} must be one of {LR_SCHEDULES}, got {name!r}")


def with_lr_schedule(optimizer: torch.optim.Optimizer, module: L.LightningModule, name: str,
                     warmup_epochs: float = 0.0, min_lr_ratio: float = 0.0, key: str = "lr_scheduler.name"):
    """``optimizer`` as ``module.configure_optimizers`` returns it under the schedule ``name``: ``constant``
    (the optimizer alone; no trainer needed) or ``cosine``: a linear warm-up over ``warmup_epochs`` then a
    cosine decay to ``min_lr_ratio`` x lr at the last step of the module's trainer, stepped per optimizer
    step. ``key`` names the setting in errors."""
    check_lr_schedule(name, key)
    if name == "constant":
        return optimizer
    trainer = module.trainer
    total = int(trainer.estimated_stepping_batches)
    per_epoch = total / max(1, trainer.max_epochs) if (trainer.max_epochs or 0) > 0 else \
        trainer.num_training_batches / trainer.accumulate_grad_batches
    if not math.isfinite(per_epoch):
        raise ValueError(f"{key}=cosine needs a sized training dataloader to count epochs")
    warmup = int(round(warmup_epochs * per_epoch))

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, total - warmup))
        return min_lr_ratio + (1.0 - min_lr_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
