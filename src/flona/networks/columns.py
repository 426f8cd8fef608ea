"""Per-image-column readouts of a CNN feature map: one learned attention query per column over the map's
positions (with a 2-D sinusoidal positional encoding), as F3Loc reads its depth rays. The localizer's
column-depth network and the policy's obstacle head both read a frame this way."""

from __future__ import annotations

import math

import torch
from torch import nn


def positional_encoding_2d(height: int, width: int, dim: int, device=None) -> torch.Tensor:
    """(height * width, dim) sinusoidal encoding, row-major: half the channels encode the row, half the column."""
    if dim % 4:
        raise ValueError(f"the positional encoding needs a dimension divisible by 4, got {dim}")
    quarter = dim // 4
    freq = torch.exp(-math.log(10000.0) * torch.arange(quarter, device=device, dtype=torch.float32) / quarter)
    rows = torch.arange(height, device=device, dtype=torch.float32)[:, None] * freq  # (h, q)
    cols = torch.arange(width, device=device, dtype=torch.float32)[:, None] * freq  # (w, q)
    enc_r = torch.cat([rows.sin(), rows.cos()], -1)[:, None, :].expand(height, width, 2 * quarter)
    enc_c = torch.cat([cols.sin(), cols.cos()], -1)[None, :, :].expand(height, width, 2 * quarter)
    return torch.cat([enc_r, enc_c], -1).reshape(height * width, dim)


class ColumnAttention(nn.Module):
    """(B, channels, h, w) feature map -> (B, num_columns, outputs): one reading per image column (column 0 = the
    left edge), each a learned query's attention over the projected, position-encoded map, then a small MLP."""

    def __init__(self, channels: int, num_columns: int, outputs: int, embed_dim: int = 128, num_heads: int = 8,
                 dropout: float = 0.0):
        super().__init__()
        if num_columns < 1:
            raise ValueError(f"need num_columns >= 1, got {num_columns}")
        if embed_dim % num_heads or embed_dim % 4:
            raise ValueError(f"embed_dim ({embed_dim}) must be divisible by num_heads ({num_heads}) and by 4")
        self.num_columns, self.embed_dim = num_columns, embed_dim
        self.proj = nn.Linear(channels, embed_dim)
        self.queries = nn.Parameter(torch.randn(num_columns, embed_dim) * 0.02)
        self.attention = nn.MultiheadAttention(embed_dim, num_heads, dropout=dropout, batch_first=True)
        self.norm = nn.LayerNorm(embed_dim)
        self.head = nn.Sequential(nn.Linear(embed_dim, embed_dim), nn.GELU(), nn.Linear(embed_dim, outputs))

    def read(self, feats: torch.Tensor) -> torch.Tensor:
        if feats.ndim != 4 or feats.shape[1] != self.proj.in_features:
            raise ValueError(f"expected a feature map (B, {self.proj.in_features}, h, w), got {tuple(feats.shape)}")
        b, _, h, w = feats.shape
        tokens = self.proj(feats.flatten(2).transpose(1, 2))  # (B, h*w, D)
        tokens = tokens + positional_encoding_2d(h, w, self.embed_dim, feats.device).to(tokens.dtype)
        queries = self.queries.unsqueeze(0).expand(b, -1, -1)
        attended, _ = self.attention(queries, tokens, tokens, need_weights=False)  # (B, N, D)
        return self.head(self.norm(attended + queries))


class ColumnDistanceHead(ColumnAttention):
    """(B, channels, h, w) feature map -> (B, num_columns) one distance per image column (metres)."""

    def __init__(self, channels: int, num_columns: int, embed_dim: int = 128, num_heads: int = 8):
        super().__init__(channels, num_columns, 1, embed_dim, num_heads)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        return self.read(feats).squeeze(-1)
