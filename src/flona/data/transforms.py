"""Image preprocessing shared by training, rollouts and the localizer: square crop, resize, normalise."""

from __future__ import annotations

import cv2
import numpy as np
import torch

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def center_square(image: np.ndarray) -> np.ndarray:
    """The largest centred square of a (H, W, ...) image."""
    h, w = image.shape[:2]
    s = min(h, w)
    r0, c0 = (h - s) // 2, (w - s) // 2
    return image[r0:r0 + s, c0:c0 + s]


def pad_square(image: np.ndarray, value: int = 255) -> np.ndarray:
    """Pad a (H, W, ...) image to a centred square with ``value`` (white: free space on maps)."""
    h, w = image.shape[:2]
    s = max(h, w)
    pad = [((s - h) // 2, s - h - (s - h) // 2), ((s - w) // 2, s - w - (s - w) // 2)] + [(0, 0)] * (image.ndim - 2)
    return np.pad(image, pad, constant_values=value)


def prepare_image(image: np.ndarray, size: int, square: str = "crop") -> np.ndarray:
    """(H, W, 3) or (H, W) uint8 -> (3, size, size) float32, made square, resized, ImageNet-normalised.

    ``square="crop"`` keeps the centre (camera frames); ``"pad"`` keeps everything (floor plans).
    Grey images (floor plans) are replicated to three channels.
    """
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"expected a uint8 (H, W) or (H, W, 3) image, got {image.dtype} {image.shape}")
    if square not in ("crop", "pad"):
        raise ValueError(f"square must be 'crop' or 'pad', got {square!r}")
    square = center_square(image) if square == "crop" else pad_square(image)
    if square.shape[0] != size:
        interp = cv2.INTER_AREA if square.shape[0] > size else cv2.INTER_LINEAR
        square = cv2.resize(square, (size, size), interpolation=interp)
    if square.ndim == 2:
        square = np.repeat(square[:, :, None], 3, axis=2)
    x = (square.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def prepare_images(images: list[np.ndarray], size: int, square: str = "crop") -> torch.Tensor:
    """A list of N uint8 images -> (N, 3, size, size) float32 tensor."""
    return torch.from_numpy(np.stack([prepare_image(im, size, square) for im in images]))
