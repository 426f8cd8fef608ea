"""Fusion of observation and floor-plan tokens: positional encoding, transformer encoder, masked mean pool."""

from __future__ import annotations

import math

import torch
from torch import nn

POSITIONAL = ("sinusoidal", "learned")


class PositionalEncoding(nn.Module):
    """Adds a position code to (B, N, d_model) tokens: fixed sinusoids or a learned table (N <= max_tokens)."""

    def __init__(self, d_model: int, max_tokens: int, kind: str = "sinusoidal"):
        super().__init__()
        if kind not in POSITIONAL:
            raise ValueError(f"positional encoding must be one of {POSITIONAL}, got {kind!r}")
        if kind == "learned":
            self.table = nn.Parameter(torch.randn(max_tokens, d_model) * 0.02)
        else:
            position = torch.arange(max_tokens, dtype=torch.float32)[:, None]
            freq = torch.exp(torch.arange(0, d_model, 2, dtype=torch.float32) * (-math.log(10000.0) / d_model))
            table = torch.zeros(max_tokens, d_model)
            table[:, 0::2] = torch.sin(position * freq)
            table[:, 1::2] = torch.cos(position * freq[: d_model // 2])
            self.register_buffer("table", table, persistent=False)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        n = tokens.shape[1]
        if n > self.table.shape[0]:
            raise ValueError(f"{n} tokens but the positional encoding holds {self.table.shape[0]}")
        return tokens + self.table[:n]


def masked_mean(tokens: torch.Tensor, padding_mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of (B, N, d) tokens over N, leaving out those where ``padding_mask`` (B, N) is True."""
    if padding_mask is None:
        return tokens.mean(dim=1)
    keep = (~padding_mask).to(tokens.dtype)[..., None]
    return (tokens * keep).sum(dim=1) / keep.sum(dim=1).clamp(min=1.0)


class ContextFusion(nn.Module):
    """(B, N, d_model) tokens [+ (B, N) bool key-padding mask, True = ignore] -> (B, d_model) context.

    A pre-norm ``nn.TransformerEncoder`` over position-coded tokens, then the mean over the tokens
    that are not masked, so a masked token influences neither attention nor the pool.
    """

    def __init__(self, d_model: int = 256, num_layers: int = 4, num_heads: int = 4, ff_mult: int = 4,
                 dropout: float = 0.1, positional: str = "sinusoidal", max_tokens: int = 16):
        super().__init__()
        self.positional = PositionalEncoding(d_model, max_tokens, positional)
        layer = nn.TransformerEncoderLayer(d_model, num_heads, dim_feedforward=ff_mult * d_model, dropout=dropout,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, num_layers, enable_nested_tensor=False)

    def forward(self, tokens: torch.Tensor, padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        if tokens.ndim != 3:
            raise ValueError(f"expected tokens (B, N, d_model), got {tuple(tokens.shape)}")
        if padding_mask is not None:
            if padding_mask.shape != tokens.shape[:2] or padding_mask.dtype != torch.bool:
                raise ValueError(f"padding mask must be bool {tuple(tokens.shape[:2])}, got "
                                 f"{padding_mask.dtype} {tuple(padding_mask.shape)}")
        encoded = self.transformer(self.positional(tokens), src_key_padding_mask=padding_mask)
        return masked_mean(encoded, padding_mask)
