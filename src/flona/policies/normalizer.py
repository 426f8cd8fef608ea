"""Action normalisation between robot-frame waypoints (metres) and the diffusion space ([-1, 1] deltas).

The statistics live in buffers, so a checkpoint carries them and a restored policy decodes exactly
as the one that was trained (a common cause of self-trained diffusion policies misbehaving).
"""

from __future__ import annotations

import torch
from torch import nn


class ActionNormalizer(nn.Module):
    """waypoints (B, H, 2) robot-frame metres <-> normalised per-step deltas (B, H, 2).

    encode: divide by ``spacing`` (metres per frame), take per-step deltas (the first from the origin,
    i.e. the current position), map [low, high] (in frame-spacing units) linearly to [-1, 1].
    decode: the inverse (un-scale, cumulative sum, times ``spacing``).
    """

    def __init__(self, spacing: float = 0.045, low: tuple[float, float] | list[float] = (-2.5, -4.0),
                 high: tuple[float, float] | list[float] = (5.0, 4.0)):
        super().__init__()
        low_t = torch.as_tensor(low, dtype=torch.float32)
        high_t = torch.as_tensor(high, dtype=torch.float32)
        if spacing <= 0:
            raise ValueError(f"spacing must be positive, got {spacing}")
        if low_t.shape != (2,) or high_t.shape != (2,) or not bool((high_t > low_t).all()):
            raise ValueError(f"low and high must be 2 numbers each with high > low, got {low} and {high}")
        self.register_buffer("spacing", torch.tensor(float(spacing)))
        self.register_buffer("low", low_t)
        self.register_buffer("high", high_t)

    def _check(self, x: torch.Tensor, what: str) -> None:
        if x.ndim != 3 or x.shape[-1] != 2:
            raise ValueError(f"expected {what} (B, H, 2), got {tuple(x.shape)}")

    def encode(self, waypoints: torch.Tensor) -> torch.Tensor:
        """(B, H, 2) robot-frame waypoints in metres -> (B, H, 2) normalised deltas (in [-1, 1] within range)."""
        self._check(waypoints, "waypoints")
        steps = waypoints / self.spacing
        deltas = torch.diff(steps, dim=1, prepend=torch.zeros_like(steps[:, :1]))
        return 2.0 * (deltas - self.low) / (self.high - self.low) - 1.0

    def fit(self, waypoints: torch.Tensor, quantile: float = 0.0, margin: float = 0.1) -> None:
        """Set [low, high] from (N, H, 2) robot-frame waypoints (metres): the range of their per-step deltas
        between the ``quantile`` and 1 - ``quantile`` quantiles (rare large steps would otherwise squeeze the
        typical ones into a sliver of [-1, 1]), ``margin`` of its width wider on both sides."""
        self._check(waypoints, "waypoints")
        steps = waypoints.float() / self.spacing
        deltas = torch.diff(steps, dim=1, prepend=torch.zeros_like(steps[:, :1])).reshape(-1, 2)
        low, high = torch.quantile(deltas, torch.tensor([quantile, 1.0 - quantile]), dim=0)
        width = (high - low).clamp(min=1e-3)
        self.low.copy_(low - margin * width)
        self.high.copy_(high + margin * width)

    def clamped_share(self, actions: torch.Tensor) -> torch.Tensor:
        """() share of the normalised ``actions``' values outside [-1, 1]: what the diffusion's clipping cuts."""
        return (actions.abs() > 1.0).float().mean()

    def decode(self, actions: torch.Tensor) -> torch.Tensor:
        """(B, H, 2) normalised deltas -> (B, H, 2) robot-frame waypoints in metres."""
        self._check(actions, "actions")
        deltas = (actions + 1.0) * 0.5 * (self.high - self.low) + self.low
        return torch.cumsum(deltas, dim=1) * self.spacing
