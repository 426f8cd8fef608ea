"""Small MLP heads on the context: f_d (distance to goal) and f_p (pose, Naive-FloDiff)."""

from __future__ import annotations

import torch
from torch import nn


class MLPHead(nn.Module):
    """(B, in_dim) -> (B, out_dim): Linear layers with ReLU between them (none after the last)."""

    def __init__(self, in_dim: int, out_dim: int, hidden: tuple[int, ...] | list[int] = (64, 16)):
        super().__init__()
        dims = [in_dim, *hidden, out_dim]
        layers: list[nn.Module] = []
        for i, o in zip(dims[:-1], dims[1:]):
            layers += [nn.Linear(i, o), nn.ReLU()]
        self.net = nn.Sequential(*layers[:-1])
        self.in_dim = in_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 2 or x.shape[1] != self.in_dim:
            raise ValueError(f"expected (B, {self.in_dim}), got {tuple(x.shape)}")
        return self.net(x)
