"""Running a network in eval mode for inference, whatever mode it is in."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn


@contextlib.contextmanager
def evaluation_mode(module: nn.Module, inference: bool = True) -> Iterator[nn.Module]:
    """``module`` in eval mode and without autograd inside the block, its mode restored after. The mode is only
    switched when the module is training: a switch walks every submodule, and rollouts infer once per step.

    ``inference``: ``torch.inference_mode`` (the faster; tensors made inside cannot be modified in place or
    join autograd after), else ``torch.no_grad``."""
    was_training = module.training
    if was_training:
        module.eval()
    try:
        with torch.inference_mode() if inference else torch.no_grad():
            yield module
    finally:
        if was_training:
            module.train()
