"""All trainable parts of a FloDiff policy as one plain module: psi, phi, fusion, the pose/goal projection,
the noise-predicting U-Net and the heads (``FloDiffPolicy`` trains it)."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
from torch import nn

from flona.networks import ConditionalUnet1D, ContextFusion, FloorPlanEncoder, MLPHead, ObservationEncoder
from flona.networks.columns import ColumnDistanceHead
from flona.policies.settings import EncoderConfig, FusionConfig, HeadsConfig, UNetConfig


class Encoded(NamedTuple):
    """What the networks compute from the observations before denoising."""
    context: torch.Tensor            # (B, d_model) pooled transformer output
    cond: torch.Tensor               # (B, d_model) c_t after the pose/goal projection
    pose: torch.Tensor | None        # (B, 4) naive: predicted [position, heading point] / pose_scale
    tokens: torch.Tensor             # (B, C+1, d_model) the frames' tokens, oldest first
    features: torch.Tensor | None = None  # (B, F) the relative condition's raw features (None: absolute)


class FloDiffNet(nn.Module):
    """All trainable parts: psi, phi, fusion, the pose/goal projection, the U-Net and the heads."""

    def __init__(self, variant: str, context_size: int, d_model: int, floor_plan_input: str,
                 encoder: EncoderConfig, fusion: FusionConfig, unet: UNetConfig, heads: HeadsConfig,
                 relative_features: int = 0, horizon: int = 32):
        super().__init__()
        enc = dataclasses.asdict(encoder)
        self.obs_encoder = ObservationEncoder(d_model=d_model, **enc)
        # Loc-Diff masks the floor-plan token everywhere, so it has no floor-plan encoder to train.
        self.plan_encoder = (None if variant == "loc_diff"
                             else FloorPlanEncoder(floor_plan_input, d_model=d_model, **enc))
        self.fusion = ContextFusion(d_model, max_tokens=context_size + 2, **dataclasses.asdict(fusion))
        # absolute: [position, goal, heading point] -> one Linear (the paper); relative: features embedded first
        self.features = (nn.Sequential(nn.Linear(relative_features, 128), nn.Mish(), nn.Linear(128, 128))
                         if relative_features else None)
        self.condition = nn.Linear(d_model + (128 if relative_features else 6), d_model)
        self.unet = ConditionalUnet1D(action_dim=2, cond_dim=d_model, **dataclasses.asdict(unet))
        self.distance_head = MLPHead(d_model, 1, heads.distance_hidden)
        self.pose_head = MLPHead(d_model, 4, heads.pose_hidden) if variant == "naive" else None
        # a direct regression signal: the denoiser's condition must tell where the chunk goes, not only its spread;
        # on the raw features it is a regression of its own that the denoiser's training cannot pull elsewhere
        self.residual_input = heads.residual_input
        self.residual_head = None
        if heads.residual:
            if heads.residual_input == "features" and not relative_features:
                raise ValueError("model.heads.residual_input=features reads the relative condition's features: use "
                                 "model.inputs.condition=relative")
            width = relative_features if heads.residual_input == "features" else d_model
            self.residual_head = MLPHead(width, horizon * 2, heads.residual_hidden)
        # an auxiliary task for psi: the current frame must tell how far each column's obstacle is
        self.obstacle_input, self.obstacle_feature_index = heads.obstacle_input, heads.obstacle_feature_index
        self.obstacle_head = None
        if heads.obstacle_columns and heads.obstacle_input == "token":
            self.obstacle_head = MLPHead(d_model, heads.obstacle_columns, heads.obstacle_hidden)
        elif heads.obstacle_columns:
            stages = len(self.obs_encoder.encoder.backbone.feature_info)
            if not -stages <= heads.obstacle_feature_index < stages:
                raise ValueError(f"model.heads.obstacle_feature_index must name one of psi's {stages} feature "
                                 f"stages (-{stages} to {stages - 1}), got {heads.obstacle_feature_index}")
            channels = self.obs_encoder.encoder.feature_channels(heads.obstacle_feature_index)
            self.obstacle_head = ColumnDistanceHead(channels, heads.obstacle_columns)
        self.detach_pose = heads.detach_pose

    def chunk_mean(self, enc: Encoded) -> torch.Tensor | None:
        """The residual head: c_t or the raw features (``heads.residual_input``) -> (B, H, 2) normalised chunk
        mean; None without the head."""
        if self.residual_head is None:
            return None
        x = enc.features if self.residual_input == "features" else enc.cond
        return self.residual_head(x).view(x.shape[0], -1, 2)

    def encode_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """psi on single frames: (N, 3, S, S) normalised frames -> (N, d_model) tokens (each frame alone)."""
        return self.obs_encoder.encoder(frames)

    def obstacle_depths(self, frames: torch.Tensor, tokens: torch.Tensor | None = None) -> torch.Tensor:
        """The obstacle head: (N, 3, S, S) normalised frames [and their (N, d_model) tokens, if at hand] ->
        (N, obstacle_columns) metres to the nearest obstacle along each column's ray."""
        if self.obstacle_head is None:
            raise ValueError("this network has no obstacle head (model.heads.obstacle_columns=0)")
        if self.obstacle_input == "token":
            return self.obstacle_head(self.encode_frames(frames) if tokens is None else tokens)
        return self.obstacle_head(self.obs_encoder.encoder.feature_map(frames, self.obstacle_feature_index))

    def encode_floor_plan(self, floor_plan: torch.Tensor, current_frame: torch.Tensor | None) -> torch.Tensor:
        """phi: (B, 3, S, S) floor plan [+ (B, 3, S, S) current frame with rgb_and_plan] -> (B, d_model)."""
        if self.plan_encoder is None:
            raise ValueError("the loc_diff variant masks the floor plan: it has no floor-plan encoder")
        return self.plan_encoder(floor_plan, current_frame)

    def encode(self, obs_tokens: torch.Tensor, plan_token: torch.Tensor | None, goal: torch.Tensor | None,
               pose: torch.Tensor | None, features: torch.Tensor | None = None) -> Encoded:
        """Tokens -> context -> c_t. ``obs_tokens`` (B, C+1, d_model) per frame (``encode_frames``), oldest
        first; ``plan_token`` (B, d_model) (``encode_floor_plan``), None means mask it. Absolute: ``goal``
        (B, 2) and ``pose`` (B, 4) [position, heading point] in pose_scale units, ``pose`` None means
        predict it (naive). Relative: ``features`` (B, F), the robot-frame goal and route."""
        b = obs_tokens.shape[0]
        mask = None
        if plan_token is None:
            plan_token = obs_tokens.new_zeros(b, obs_tokens.shape[2])
            mask = torch.zeros(b, obs_tokens.shape[1] + 1, dtype=torch.bool, device=obs_tokens.device)
            mask[:, -1] = True
        context = self.fusion(torch.cat([obs_tokens, plan_token[:, None]], dim=1), mask)
        if self.features is not None:
            return Encoded(context, self.condition(torch.cat([context, self.features(features)], dim=1)), None,
                           obs_tokens, features)
        predicted = None
        if pose is None:
            predicted = self.pose_head(context)
            pose = predicted.detach() if self.detach_pose else predicted
        cond = self.condition(torch.cat([context, pose[:, :2], goal, pose[:, 2:]], dim=1))
        return Encoded(context, cond, predicted, obs_tokens)
