"""The exponential moving average of a network's weights (``model.ema``), updated after each training step."""

from __future__ import annotations

import torch
from torch import nn

from flona.policies.settings import EMAConfig


@torch.no_grad()
def update_ema(ema: nn.Module, live: nn.Module, cfg: EMAConfig, step: int) -> None:
    """Move ``ema``'s parameters towards ``live``'s by the decay of ``step`` (warming up from 0 to
    ``cfg.max_decay``); buffers (norm statistics) are copied as they are."""
    decay = min(cfg.max_decay, 1.0 - (1.0 + step / cfg.inv_gamma) ** -cfg.power)
    torch._foreach_lerp_(list(ema.parameters()), list(live.parameters()), 1.0 - decay)
    for e, b in zip(ema.buffers(), live.buffers()):
        e.copy_(b)
