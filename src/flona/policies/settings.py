"""The settings of a FloDiff policy (``conf/model/*.yaml``), one dataclass per section of the model config;
``FloDiffPolicy`` checks every section against them (unknown keys are named in the error)."""

from __future__ import annotations

import math
from dataclasses import dataclass

@dataclass
class EncoderConfig:
    name: str = "efficientnet_b0"
    norm: str = "group"          # batch | group (GroupNorm, the authors' choice)
    groups: int = 8
    channels_last: bool = True
    pretrained: bool = False     # the paper trains from scratch


@dataclass
class FusionConfig:
    num_layers: int = 4
    num_heads: int = 4
    ff_mult: int = 4
    dropout: float = 0.1
    positional: str = "sinusoidal"  # sinusoidal | learned


@dataclass
class UNetConfig:
    down_dims: tuple[int, ...] = (64, 128, 256)
    kernel_size: int = 3
    groups: int = 8
    step_embed_dim: int = 256
    film_scale: bool = False     # False: additive FiLM (the authors' code); True: scale and bias


OBSTACLE_INPUTS = ("token", "features")
RESIDUAL_INPUTS = ("cond", "features")


@dataclass
class HeadsConfig:
    distance_hidden: tuple[int, ...] = (64, 16)
    pose_hidden: tuple[int, ...] = (64, 16)
    detach_pose: bool = False    # naive: stop the diffusion loss's gradient through the predicted pose
    obstacle_columns: int = 0    # > 0: an auxiliary head reads the obstacle depth of this many columns of the current
    #                              frame (obstacle_input; supervised by the traversability map; 0: no head)
    obstacle_hidden: tuple[int, ...] = (256,)  # the token's MLP (obstacle_input token)
    obstacle_input: str = "token"  # token: the frame's token through an MLP | features: one attention query per
    #                                column over psi's feature stage obstacle_feature_index (the localizer's readout)
    obstacle_feature_index: int = -2  # timm feature stage (-2: stride 16)
    residual: bool = False       # a regression head predicts the mean of the normalised chunk from c_t (trained on
    #                              its squared error); the diffusion then denoises only what the expert adds to it
    residual_hidden: tuple[int, ...] = (256, 256)
    residual_input: str = "cond"  # cond: c_t (shared with the denoiser) | features: the relative condition's raw
    #                               features alone (goal vector, route cue, plan rays, camera depths), no tokens

    def __post_init__(self):
        if not isinstance(self.obstacle_columns, int) or self.obstacle_columns < 0:
            raise ValueError(f"model.heads.obstacle_columns must be an integer >= 0, got {self.obstacle_columns!r}")
        if self.obstacle_input not in OBSTACLE_INPUTS:
            raise ValueError(f"model.heads.obstacle_input must be one of {OBSTACLE_INPUTS}, got {self.obstacle_input!r}")
        if self.residual_input not in RESIDUAL_INPUTS:
            raise ValueError(f"model.heads.residual_input must be one of {RESIDUAL_INPUTS}, "
                             f"got {self.residual_input!r}")


@dataclass
class NormalizerConfig:
    spacing: float = 0.045
    low: tuple[float, ...] = (-2.5, -4.0)
    high: tuple[float, ...] = (5.0, 4.0)
    fit: bool = False            # true: low/high from the training data's steps before training (kept in the checkpoint)
    fit_margin: float = 0.1      # share of the fitted range added on both sides
    fit_quantile: float = 0.0    # share of the steps left outside the fitted range on each side (0: min to max)


SAMPLERS = ("ddpm", "ddim")


def check_sampler(inference: str, steps: int, train_steps: int,
                  keys: tuple[str, str] = ("model.diffusion.inference", "model.diffusion.num_inference_steps")):
    """Raise a ValueError naming ``keys`` unless ``inference`` is a sampler and 1 <= ``steps`` <= ``train_steps``."""
    if inference not in SAMPLERS:
        raise ValueError(f"{keys[0]} must be one of {SAMPLERS}, got {inference!r}")
    if not isinstance(steps, int) or not 1 <= steps <= train_steps:
        raise ValueError(f"{keys[1]} must be an integer from 1 to model.diffusion.num_train_timesteps "
                         f"({train_steps}), got {steps!r}")


@dataclass
class DiffusionConfig:
    num_train_timesteps: int = 10
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample: bool = True
    inference: str = "ddpm"      # ddpm | ddim
    num_inference_steps: int = 10  # denoising steps at inference, 1..num_train_timesteps

    def __post_init__(self):
        check_sampler(self.inference, self.num_inference_steps, self.num_train_timesteps)


@dataclass
class LossWeights:
    diffusion: float = 1.0       # the authors' code: 0.999
    distance: float = 0.001
    pose: float = 0.005          # naive only
    obstacle: float = 0.1        # the obstacle head's L1 (metres), with model.heads.obstacle_columns > 0
    deviation: float = 0.0       # each sample's diffusion loss weighs 1 + this x the largest distance (metres) of its
    #                              expert chunk from the prior (the route cue: avoidance samples count more); 0: plain mean
    residual: float = 1.0        # the residual head's squared error (normalised chunk), with model.heads.residual

    def __post_init__(self):
        if not math.isfinite(self.deviation) or self.deviation < 0:
            raise ValueError(f"model.loss_weights.deviation must be a finite number >= 0, got {self.deviation}")
        if not math.isfinite(self.residual) or self.residual < 0:
            raise ValueError(f"model.loss_weights.residual must be a finite number >= 0, got {self.residual}")
        if not math.isfinite(self.obstacle) or self.obstacle < 0:
            raise ValueError(f"model.loss_weights.obstacle must be a finite number >= 0, got {self.obstacle}")


@dataclass
class OptimizerConfig:
    lr: float = 1e-4
    weight_decay: float = 0.01
    betas: tuple[float, ...] = (0.9, 0.999)
    fused: bool = True           # one fused kernel for all parameters (CPU and CUDA), ~3x faster steps


@dataclass
class LRSchedulerConfig:
    name: str = "constant"       # constant (paper) | cosine (authors' code, with warm-up)
    warmup_epochs: float = 4.0
    min_lr_ratio: float = 0.0


@dataclass
class EMAConfig:
    enabled: bool = False
    power: float = 0.75          # decay = 1 - (1 + step / inv_gamma) ** -power, capped at max_decay
    inv_gamma: float = 1.0
    max_decay: float = 0.9999
