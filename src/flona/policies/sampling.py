"""The diffusion of a FloDiff policy: the training noise schedule and the reverse process that samples chunks.

DDPM with ``DiffusionConfig``'s schedule for training (epsilon prediction); sampling with DDPM or DDIM in
any number of the training steps (``set_sampler``), the timesteps computed once.
"""

from __future__ import annotations

import dataclasses

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from diffusers.utils.torch_utils import randn_tensor

from flona.policies.settings import DiffusionConfig, check_sampler


class Diffusion:
    """``noise`` (the training DDPM) and ``sampler`` (the reverse process) of ``config``."""

    def __init__(self, config: DiffusionConfig):
        self.config = config
        self.noise = DDPMScheduler(**self._kwargs)
        self.sampler = self._sampler(config.inference, config.num_inference_steps)

    @property
    def _kwargs(self) -> dict:
        d = self.config
        return dict(num_train_timesteps=d.num_train_timesteps, beta_schedule=d.beta_schedule,
                    prediction_type="epsilon", clip_sample=d.clip_sample)

    def _sampler(self, inference: str, steps: int):
        scheduler = (DDPMScheduler if inference == "ddpm" else DDIMScheduler)(**self._kwargs)
        scheduler.set_timesteps(steps)
        return scheduler

    def set_sampler(self, inference: str | None, steps: int | None, keys: tuple[str, str]) -> DiffusionConfig:
        """Sample with ``inference`` in ``steps`` steps from now on (None: keep the current); returns the
        updated config. ``keys`` name the settings in errors."""
        d = self.config
        inference = d.inference if inference is None else inference
        steps = d.num_inference_steps if steps is None else steps
        check_sampler(inference, steps, d.num_train_timesteps, keys)
        self.config = dataclasses.replace(d, inference=inference, num_inference_steps=steps)
        self.sampler = self._sampler(inference, steps)
        return self.config

    def sample(self, unet, cond: torch.Tensor, num_samples: int, horizon: int,
               generator: torch.Generator | list[torch.Generator] | None) -> torch.Tensor:
        """(B * num_samples, horizon, 2) normalised chunks denoised by ``unet`` under (B, d) ``cond``, the
        chunks of one row together. ``generator``: one (CPU) generator for the batch, a list of B (a row's
        initial and step noise then come from its own generator alone, whatever else is in the batch), or None
        (the global RNG)."""
        b = cond.shape[0]
        if isinstance(generator, (list, tuple)):
            if len(generator) != b:
                raise ValueError(f"{len(generator)} generators for a batch of {b}: give one per sample")
            generator = [g for g in generator for _ in range(num_samples)]  # one per chunk, in chunk order
        cond = cond.repeat_interleave(num_samples, dim=0)
        x = randn_tensor((b * num_samples, horizon, 2), generator=generator, device=cond.device,
                         dtype=torch.float32).to(cond)
        for t in self.sampler.timesteps:
            eps = unet(x, t.to(cond.device), cond)
            x = self.sampler.step(eps, t, x, generator=generator).prev_sample
        return x
