"""Floor-plan depth of image columns: the depth bins, their expectation and the labels.

Camera convention (checked against pybullet renders in the tests): the camera looks along ``yaw``;
image column ``u`` of ``N`` equal columns sees the world angle ``yaw + atan((N/2 - u - 0.5) / f)``
with ``f = (N/2) / tan(hfov/2)``, i.e. the left of the image is counter-clockwise of the heading
(positive angles, the world's math frame). Square frames have hfov = the camera's vertical fov.
The floor-plan depth of a column is the ray-cast distance to the floor-plan wall along its angle
times the cosine of the angle (planar depth, furniture ignored).
"""

from __future__ import annotations

import numpy as np
import torch

from flona.planning.raycast import RayCaster, column_angles


class DepthBins:
    """``num_bins`` depth bins uniform in d^exponent on [d_min, d_max] metres (F3Loc: 128, -0.2, 0.1-15 m)."""

    def __init__(self, num_bins: int = 128, d_min: float = 0.1, d_max: float = 15.0, exponent: float = -0.2):
        if num_bins < 2:
            raise ValueError(f"num_bins must be at least 2, got {num_bins}")
        if not 0 < d_min < d_max:
            raise ValueError(f"need 0 < d_min < d_max, got d_min={d_min}, d_max={d_max}")
        if exponent == 0:
            raise ValueError("exponent must be non-zero")
        self.d_min, self.d_max, self.exponent = float(d_min), float(d_max), float(exponent)
        u = np.linspace(d_min ** exponent, d_max ** exponent, num_bins)
        self.centres = (u ** (1.0 / exponent)).astype(np.float32)  # (K,) metres, increasing

    def __len__(self) -> int:
        return len(self.centres)

    @property
    def edges(self) -> np.ndarray:
        """(K + 1,) float64 metres, increasing: the bins' bounds, halfway between centres in d^exponent,
        d_min and d_max outermost."""
        u = self.centres.astype(np.float64) ** self.exponent
        inner = ((u[:-1] + u[1:]) / 2) ** (1.0 / self.exponent)
        return np.concatenate([[self.d_min], inner, [self.d_max]])

    def expectation(self, logits: torch.Tensor) -> torch.Tensor:
        """(..., K) logits -> (...) expected depth in metres under their softmax."""
        return self.mean_of(torch.softmax(self._checked(logits), dim=-1))

    def quantile(self, logits: torch.Tensor, q: float) -> torch.Tensor:
        """(..., K) logits -> (...) metres: the centre of the first bin at which their softmax's distribution
        function reaches ``q`` in (0, 1) (small q: the nearest depth the network finds plausible)."""
        return self.quantile_of(torch.softmax(self._checked(logits), dim=-1), q)

    def mean_of(self, probs: torch.Tensor) -> torch.Tensor:
        """(..., K) bin probabilities -> (...) their expected depth, metres."""
        return self._checked(probs) @ self._centres(probs)

    def quantile_of(self, probs: torch.Tensor, q: float) -> torch.Tensor:
        """(..., K) bin probabilities -> (...) metres: the centre of the first bin where their distribution
        function reaches ``q`` in (0, 1)."""
        if not 0 < q < 1:
            raise ValueError(f"a depth quantile must lie in (0, 1), got {q}")
        first = (self._checked(probs).cumsum(-1) < q).sum(-1).clamp(max=len(self) - 1)
        return self._centres(probs)[first]

    def _checked(self, values: torch.Tensor) -> torch.Tensor:
        if values.shape[-1] != len(self):
            raise ValueError(f"expected {len(self)} bins in the last dimension, got shape {tuple(values.shape)}")
        return values

    def _centres(self, like: torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(self.centres, dtype=like.dtype, device=like.device)

    def soft_labels(self, depths: torch.Tensor) -> torch.Tensor:
        """(...) metres -> (..., K) target distribution: each depth's weight split between its two nearest bins,
        linearly in d^exponent (the bins' own spacing), so that its expectation is the depth (clipped to
        [d_min, d_max])."""
        u = torch.as_tensor(self.centres, dtype=depths.dtype, device=depths.device) ** self.exponent
        x = depths.clamp(self.d_min, self.d_max) ** self.exponent
        if self.exponent < 0:  # u decreases with depth: flip so that searchsorted sees an increasing axis
            u, x = -u, -x
        hi = torch.searchsorted(u, x.contiguous()).clamp(1, len(self) - 1)
        lo = hi - 1
        w_hi = ((x - u[lo]) / (u[hi] - u[lo])).clamp(0, 1)
        target = torch.zeros(*depths.shape, len(self), dtype=depths.dtype, device=depths.device)
        target.scatter_(-1, lo.unsqueeze(-1), (1 - w_hi).unsqueeze(-1))
        return target.scatter_add_(-1, hi.unsqueeze(-1), w_hi.unsqueeze(-1))


def floorplan_depths(caster: RayCaster, poses: np.ndarray, num_columns: int, fov: float,
                     d_min: float = 0.1, d_max: float = 15.0) -> np.ndarray:
    """Floor-plan depth labels (P, N) float32 metres, clipped to [d_min, d_max], of ``poses`` (P, 3)
    [x, y, yaw] (metres, radians) for ``num_columns`` columns of a camera with horizontal ``fov`` degrees.

    The caster's ``max_range`` should be at least ``d_max / cos(fov / 2)`` so the edge columns reach d_max.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must be (P, 3) [x, y, yaw], got shape {poses.shape}")
    rel = column_angles(num_columns, fov)
    distances = caster.cast(poses[:, :2], poses[:, 2:3] + rel[None, :])
    return np.clip(distances * np.cos(rel)[None, :], d_min, d_max).astype(np.float32)
