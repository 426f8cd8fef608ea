"""Plain nn.Modules of FloDiff: image encoders, fusion transformer, conditional 1-D U-Net, MLP heads."""

from flona.networks.encoders import FloorPlanEncoder, ImageEncoder, ObservationEncoder, batch_to_group_norm
from flona.networks.fusion import ContextFusion, PositionalEncoding, masked_mean
from flona.networks.heads import MLPHead
from flona.networks.unet1d import ConditionalUnet1D

__all__ = ["ConditionalUnet1D", "ContextFusion", "FloorPlanEncoder", "ImageEncoder", "MLPHead",
           "ObservationEncoder", "PositionalEncoding", "batch_to_group_norm", "masked_mean"]
