"""Conditional 1-D U-Net noise predictor (temporal convolutions over the action chunk, FiLM conditioning).

Shapes: sample (B, H, action_dim), diffusion step (B,) or scalar, global condition (B, cond_dim)
-> predicted noise (B, H, action_dim). H must be divisible by 2 ** (len(down_dims) - 1).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalStepEmbedding(nn.Module):
    """(B,) diffusion steps -> (B, dim) sine/cosine features."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2:
            raise ValueError(f"step embedding dim must be even, got {dim}")
        self.dim = dim

    def forward(self, steps: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        scale = -math.log(10000.0) / (half - 1)
        freq = torch.exp(torch.arange(half, device=steps.device, dtype=torch.float32) * scale)
        angle = steps.float()[:, None] * freq[None]
        return torch.cat([angle.sin(), angle.cos()], dim=-1)


class ConvBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish over (B, C, H)."""

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, groups: int):
        super().__init__(nn.Conv1d(in_ch, out_ch, kernel_size, padding=kernel_size // 2),
                         nn.GroupNorm(groups, out_ch), nn.Mish())


class FiLMResBlock(nn.Module):
    """Two conv blocks with the condition injected in between (additive bias, or scale and bias)."""

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, kernel_size: int, groups: int, film_scale: bool):
        super().__init__()
        self.film_scale = film_scale
        self.out_ch = out_ch
        self.block1 = ConvBlock(in_ch, out_ch, kernel_size, groups)
        self.block2 = ConvBlock(out_ch, out_ch, kernel_size, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, out_ch * (2 if film_scale else 1)))
        self.skip = nn.Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.block1(x)
        film = self.film(cond)[..., None]
        if self.film_scale:
            scale, bias = film.split(self.out_ch, dim=1)
            h = h * scale + bias
        else:
            h = h + film
        return self.block2(h) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """Noise predictor eps_theta(a^k, k, c) for action chunks, conditioned on a global vector by FiLM.

    The FiLM input is [step embedding (step_embed_dim), global condition (cond_dim)]. Each level has two
    residual blocks; levels are joined by stride-2 convolutions down and transposed convolutions up.
    """

    def __init__(self, action_dim: int = 2, cond_dim: int = 256, step_embed_dim: int = 256,
                 down_dims: tuple[int, ...] | list[int] = (64, 128, 256), kernel_size: int = 3, groups: int = 8,
                 film_scale: bool = False):
        super().__init__()
        down_dims = list(down_dims)
        if not down_dims:
            raise ValueError("down_dims must name at least one level")
        self.action_dim = action_dim
        self.cond_dim = cond_dim
        self.horizon_multiple = 2 ** (len(down_dims) - 1)
        self.step_embedding = nn.Sequential(SinusoidalStepEmbedding(step_embed_dim),
                                            nn.Linear(step_embed_dim, 4 * step_embed_dim), nn.Mish(),
                                            nn.Linear(4 * step_embed_dim, step_embed_dim))
        film_dim = step_embed_dim + cond_dim

        def res(i, o):
            return FiLMResBlock(i, o, film_dim, kernel_size, groups, film_scale)

        dims = [action_dim, *down_dims]
        self.down = nn.ModuleList()
        for level, (i, o) in enumerate(zip(dims[:-1], dims[1:])):
            last = level == len(down_dims) - 1
            self.down.append(nn.ModuleList([res(i, o), res(o, o),
                                            nn.Identity() if last else nn.Conv1d(o, o, 3, stride=2, padding=1)]))
        self.mid = nn.ModuleList([res(down_dims[-1], down_dims[-1]), res(down_dims[-1], down_dims[-1])])
        self.up = nn.ModuleList()
        for i, o in reversed(list(zip(down_dims[:-1], down_dims[1:]))):
            # input: the deeper level's output (o channels) with the skip of level o (o channels); the
            # shallowest level's skip is not used, its resolution is restored by the last upsampling
            self.up.append(nn.ModuleList([res(2 * o, i), res(i, i), nn.ConvTranspose1d(i, i, 4, stride=2, padding=1)]))
        self.final = nn.Sequential(ConvBlock(down_dims[0], down_dims[0], kernel_size, groups),
                                   nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, sample: torch.Tensor, step: torch.Tensor | int, cond: torch.Tensor) -> torch.Tensor:
        if sample.ndim != 3 or sample.shape[-1] != self.action_dim:
            raise ValueError(f"expected sample (B, H, {self.action_dim}), got {tuple(sample.shape)}")
        b, horizon = sample.shape[:2]
        if horizon % self.horizon_multiple:
            raise ValueError(f"horizon {horizon} must be divisible by {self.horizon_multiple}")
        if cond.shape != (b, self.cond_dim):
            raise ValueError(f"expected condition ({b}, {self.cond_dim}), got {tuple(cond.shape)}")
        step = torch.as_tensor(step, device=sample.device)
        step = step.expand(b) if step.ndim == 0 else step
        film = torch.cat([self.step_embedding(step), cond], dim=-1)

        x = sample.transpose(1, 2)  # (B, action_dim, H)
        skips = []
        for block1, block2, downsample in self.down:
            x = block2(block1(x, film), film)
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = block(x, film)
        for block1, block2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(block2(block1(x, film), film))
        return self.final(x).transpose(1, 2)
