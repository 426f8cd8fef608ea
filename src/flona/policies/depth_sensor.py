"""The frozen obstacle sensor whose column depths of the current frame join a FloDiff policy's relative
condition (``model.depth_sensor``): loading it with its checks, and its depths as condition features."""

from __future__ import annotations

import torch


def load_depth_sensor(path: str, image_size: int, condition: str):
    """The ``+experiment=obstacle_depth`` network at ``path`` (an ``F3LocLocalizer``, gradients off). Refused
    (naming ``model.depth_sensor``): a relative condition missing, a localizer trained on floor-plan depths,
    frames of another size than the policy's ``image_size``."""
    from flona.errors import CheckpointError
    from flona.localization.checkpoint import load_localizer

    if condition != "relative":
        raise ValueError("model.depth_sensor: the camera depths join the relative condition; use "
                         "model.inputs.condition=relative")
    trained = load_localizer(path, "cpu", "model.depth_sensor")
    if trained.depth_map != "traversability":
        raise CheckpointError(f"model.depth_sensor={path}: a localizer trained on floor-plan depths sees no "
                              "furniture; train the obstacle sensor with +experiment=obstacle_depth")
    if (trained.image_size or image_size) != image_size:
        raise CheckpointError(f"model.depth_sensor={path} reads {trained.image_size} px frames, the policy's "
                              f"are {image_size} px (data.image_size)")
    return trained.model.requires_grad_(False)


def depth_features(depths: torch.Tensor, cap: float) -> torch.Tensor:
    """(B, N) metres -> (B, N) in [0, 1]: capped at ``cap`` metres (the sightings' range: farther is free)."""
    return depths.clamp(0.0, cap) / cap
