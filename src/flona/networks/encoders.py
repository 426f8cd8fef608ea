"""Image encoders (timm backbones trained from scratch) that turn images into d_model tokens.

psi (``ObservationEncoder``) encodes each of the C+1 context frames with shared weights; phi
(``FloorPlanEncoder``) encodes the floor plan alone (3 channels, the paper) or the 6-channel stack
[current RGB, floor plan] (the authors' code, the way NoMaD encodes an image goal).
"""

from __future__ import annotations

import math

import timm
import torch
from timm.layers import BatchNormAct2d, GroupNormAct
from torch import nn

NORMS = ("batch", "group")
FLOOR_PLAN_INPUTS = ("plan", "rgb_and_plan")


def batch_to_group_norm(module: nn.Module, groups: int = 8) -> nn.Module:
    """Replace every BatchNorm2d in ``module`` (timm's fused BatchNormAct2d too) by a GroupNorm, in place.

    Each layer gets gcd(channels, groups) groups, so any channel count works (8 groups for all the
    timm models used here). Returns ``module``.
    """
    for name, child in module.named_children():
        if isinstance(child, BatchNormAct2d):
            n = child.num_features
            new = GroupNormAct(n, math.gcd(n, groups), eps=child.eps, affine=child.affine, apply_act=False)
            new.act, new.drop = child.act, child.drop
            setattr(module, name, new)
        elif isinstance(child, nn.BatchNorm2d):
            n = child.num_features
            setattr(module, name, nn.GroupNorm(math.gcd(n, groups), n, eps=child.eps, affine=child.affine))
        else:
            batch_to_group_norm(child, groups)
    return module


class ImageEncoder(nn.Module):
    """(N, in_chans, S, S) float images -> (N, d_model) tokens: a timm backbone + a linear projection.

    ``norm="group"`` swaps BatchNorm for GroupNorm with ``groups`` groups (the authors' choice);
    ``channels_last`` runs the backbone in NHWC memory format (faster convolutions on CPU and GPU).
    """

    def __init__(self, name: str = "efficientnet_b0", in_chans: int = 3, d_model: int = 256,
                 norm: str = "group", groups: int = 8, channels_last: bool = False, pretrained: bool = False):
        super().__init__()
        if norm not in NORMS:
            raise ValueError(f"encoder norm must be one of {NORMS}, got {norm!r}")
        self.in_chans = in_chans
        self.channels_last = channels_last
        self.backbone = timm.create_model(name, pretrained=pretrained, num_classes=0, in_chans=in_chans)
        if norm == "group":
            batch_to_group_norm(self.backbone, groups)
        features = getattr(self.backbone, "head_hidden_size", None) or self.backbone.num_features
        self.project = nn.Linear(features, d_model)
        if channels_last:
            self.backbone.to(memory_format=torch.channels_last)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != self.in_chans:
            raise ValueError(f"expected images (N, {self.in_chans}, S, S), got {tuple(images.shape)}")
        if self.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        return self.project(self.backbone(images))

    def feature_channels(self, index: int) -> int:
        """Channels of the backbone's feature stage ``index`` (timm's ``feature_info``; -1 = the last)."""
        return self.backbone.feature_info[index]["num_chs"]

    def feature_map(self, images: torch.Tensor, index: int) -> torch.Tensor:
        """(N, in_chans, S, S) -> (N, C, h, w) the backbone's feature stage ``index`` (-2: stride 16 for the
        timm CNNs used here); the backbone stops there."""
        if images.ndim != 4 or images.shape[1] != self.in_chans:
            raise ValueError(f"expected images (N, {self.in_chans}, S, S), got {tuple(images.shape)}")
        if self.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        return self.backbone.forward_intermediates(images, indices=[index], intermediates_only=True,
                                                   stop_early=True)[0]


class ObservationEncoder(nn.Module):
    """psi: (B, T, 3, S, S) frames -> (B, T, d_model) tokens, one shared encoder for every frame."""

    def __init__(self, **encoder_kwargs):
        super().__init__()
        self.encoder = ImageEncoder(in_chans=3, **encoder_kwargs)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        if frames.ndim != 5 or frames.shape[2] != 3:
            raise ValueError(f"expected frames (B, T, 3, S, S), got {tuple(frames.shape)}")
        b, t = frames.shape[:2]
        return self.encoder(frames.flatten(0, 1)).view(b, t, -1)


class FloorPlanEncoder(nn.Module):
    """phi: floor plan (B, 3, S, S) [+ current frame (B, 3, S, S)] -> (B, d_model) token.

    ``floor_plan_input="plan"`` encodes the floor plan alone (paper); ``"rgb_and_plan"`` encodes the
    channel stack [current RGB, floor plan] (authors' code).
    """

    def __init__(self, floor_plan_input: str = "plan", **encoder_kwargs):
        super().__init__()
        if floor_plan_input not in FLOOR_PLAN_INPUTS:
            raise ValueError(f"floor_plan_input must be one of {FLOOR_PLAN_INPUTS}, got {floor_plan_input!r}")
        self.floor_plan_input = floor_plan_input
        self.encoder = ImageEncoder(in_chans=3 if floor_plan_input == "plan" else 6, **encoder_kwargs)

    def forward(self, floor_plan: torch.Tensor, current_frame: torch.Tensor) -> torch.Tensor:
        if self.floor_plan_input == "plan":
            return self.encoder(floor_plan)
        if current_frame.shape != floor_plan.shape:
            raise ValueError(f"current frame {tuple(current_frame.shape)} and floor plan "
                             f"{tuple(floor_plan.shape)} must have the same shape to be stacked")
        return self.encoder(torch.cat([current_frame, floor_plan], dim=1))
