"""The monocular column-depth network: a timm backbone, then one learned attention query per image column
over the feature map (``flona.networks.columns``), then logits over the depth bins."""

from __future__ import annotations

import math

import timm
import torch

from flona.networks.columns import ColumnAttention


class ColumnDepthNet(ColumnAttention):
    """(B, 3, S, S) ImageNet-normalised frames -> (B, N, K) logits over K depth bins for N image columns
    (column 0 = the left edge of the image).

    ``features_only=True`` takes stage ``feature_index`` of a timm CNN (``features_only`` models);
    False uses the model's ``forward_features`` ((B, C, h, w) maps, or ViT tokens on a square grid).
    """

    def __init__(self, backbone: str = "resnet50", pretrained: bool = False, features_only: bool = True,
                 feature_index: int = -1, num_columns: int = 40, num_bins: int = 128, embed_dim: int = 128,
                 num_heads: int = 8, dropout: float = 0.0):
        if num_bins < 2:
            raise ValueError(f"need num_bins >= 2, got {num_bins}")
        if features_only:
            cnn = timm.create_model(backbone, pretrained=pretrained, features_only=True, out_indices=(feature_index,))
            channels = cnn.feature_info.channels()[-1]
        else:
            cnn = timm.create_model(backbone, pretrained=pretrained, num_classes=0)
            channels = cnn.num_features
        super().__init__(channels, num_columns, num_bins, embed_dim, num_heads, dropout)
        self.features_only, self.backbone, self.num_bins = features_only, cnn, num_bins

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
        return self.read(self.feature_map(images))
