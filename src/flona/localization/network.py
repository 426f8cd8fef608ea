"""The monocular column-depth network: a timm backbone, then one learned attention query per image column
over the feature map (with a 2-D sinusoidal positional encoding), then logits over the depth bins."""

from __future__ import annotations

import math

import timm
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


class ColumnDepthNet(nn.Module):
    """(B, 3, S, S) ImageNet-normalised frames -> (B, N, K) logits over K depth bins for N image columns
    (column 0 = the left edge of the image).

    ``features_only=True`` takes stage ``feature_index`` of a timm CNN (``features_only`` models);
    False uses the model's ``forward_features`` ((B, C, h, w) maps, or ViT tokens on a square grid).
    """

    def __init__(self, backbone: str = "resnet50", pretrained: bool = False, features_only: bool = True,
                 feature_index: int = -1, num_columns: int = 40, num_bins: int = 128, embed_dim: int = 128,
                 num_heads: int = 8, dropout: float = 0.0):
        super().__init__()
        if num_columns < 1 or num_bins < 2:
            raise ValueError(f"need num_columns >= 1 and num_bins >= 2, got {num_columns}, {num_bins}")
        if embed_dim % num_heads or embed_dim % 4:
            raise ValueError(f"embed_dim ({embed_dim}) must be divisible by num_heads ({num_heads}) and by 4")
        self.features_only = features_only
        if features_only:
            self.backbone = timm.create_model(backbone, pretrained=pretrained, features_only=True,
                                              out_indices=(feature_index,))
            channels = self.backbone.feature_info.channels()[-1]
        else:
            self.backbone = timm.create_model(backbone, pretrained=pretrained, num_classes=0)
            channels = self.backbone.num_features
        self.num_columns, self.num_bins, self.embed_dim = num_columns, num_bins, embed_dim
        self.proj = nn.Linear(channels, embed_dim)
        self.queries = nn.Parameter(torch.randn(num_columns, embed_dim) * 0.02)
        self.attention = nn.MultiheadAttention(embed_dim, num_heads, dropout=dropout, batch_first=True)
        self.norm = nn.LayerNorm(embed_dim)
        self.head = nn.Sequential(nn.Linear(embed_dim, embed_dim), nn.GELU(), nn.Linear(embed_dim, num_bins))

    def feature_map(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) -> (B, C, h, w) backbone features."""
        if self.features_only:
            return self.backbone(images)[-1]
        feats = self.backbone.forward_features(images)
        if feats.ndim == 3:  # ViT tokens: drop class / register tokens, fold the patch grid
            feats = feats[:, getattr(self.backbone, "num_prefix_tokens", 0):]
            side = math.isqrt(feats.shape[1])
            if side * side != feats.shape[1]:
                raise ValueError(f"cannot fold {feats.shape[1]} tokens into a square patch grid")
            feats = feats.transpose(1, 2).reshape(feats.shape[0], feats.shape[2], side, side)
        if feats.ndim != 4:
            raise ValueError(f"backbone features must be (B, C, h, w), got shape {tuple(feats.shape)}")
        return feats

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be (B, 3, S, S), got shape {tuple(images.shape)}")
        feats = self.feature_map(images)
        b, _, h, w = feats.shape
        tokens = self.proj(feats.flatten(2).transpose(1, 2))  # (B, h*w, D)
        tokens = tokens + positional_encoding_2d(h, w, self.embed_dim, feats.device).to(tokens.dtype)
        queries = self.queries.unsqueeze(0).expand(b, -1, -1)
        attended, _ = self.attention(queries, tokens, tokens, need_weights=False)  # (B, N, D)
        return self.head(self.norm(attended + queries))
