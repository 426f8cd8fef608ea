"""Reference chunks: what a trivial driver would do next, as (B, H, 2) robot-frame metres (x ahead).

They serve twice: as the honest references of validation (a policy should beat them open loop) and
as the policy's action prior (``model.action_prior``): the diffusion model then denoises the
residual ``waypoints - prior``, so an untrained residual already follows the prior and the network
learns where the scene departs from it (furniture the floor plan does not show, off-path poses).

- ``ahead``: constant steps along the current heading;
- ``goal``: steps along the straight line to the goal, held at it (uses the goal only);
- ``route``: steps along the floor-plan route cue, held at its end (uses the floor plan).
"""

from __future__ import annotations

import torch

PRIORS = ("none", "goal", "route")


def rotate(xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Rotate (B, ..., 2) points by (B,) yaw (counter-clockwise)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    shape = (-1,) + (1,) * (xy.ndim - 2)
    c, s = c.view(shape), s.view(shape)
    return torch.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], dim=-1)


def along_polyline(points: torch.Tensor, horizon: int, spacing: float) -> torch.Tensor:
    """(B, N, 2) polylines (N >= 2) -> (B, horizon, 2): the points k * ``spacing`` metres along each,
    k = 1..horizon, held at its end."""
    b, n, _ = points.shape
    seg = points[:, 1:] - points[:, :-1]  # (B, N-1, 2)
    lengths = seg.norm(dim=-1)
    cum = torch.cat([lengths.new_zeros(b, 1), lengths.cumsum(dim=1)], dim=1)  # (B, N)
    steps = torch.arange(1, horizon + 1, device=points.device, dtype=points.dtype) * spacing
    d = torch.minimum(steps[None].expand(b, horizon), cum[:, -1:])
    idx = (torch.searchsorted(cum.contiguous(), d.contiguous(), right=True) - 1).clamp(0, n - 2)
    start = cum.gather(1, idx)
    frac = ((d - start) / lengths.gather(1, idx).clamp(min=1e-9)).clamp(0.0, 1.0)
    gather = idx[..., None].expand(b, horizon, 2)
    return points.gather(1, gather) + frac[..., None] * seg.gather(1, gather)


def straight_ahead_reference(batch_size: int, horizon: int, spacing: float, like: torch.Tensor) -> torch.Tensor:
    """(B, horizon, 2): constant ``spacing`` steps along the current heading."""
    steps = torch.arange(1, horizon + 1, device=like.device, dtype=like.dtype) * spacing
    return torch.stack([steps, torch.zeros_like(steps)], -1).expand(batch_size, horizon, 2)


def straight_line_reference(position: torch.Tensor, yaw: torch.Tensor, goal: torch.Tensor, horizon: int,
                            spacing: float) -> torch.Tensor:
    """(B, horizon, 2): ``spacing`` steps along the line from ``position`` (B, 2) m to ``goal`` (B, 2) m,
    stopping at the goal, in the robot frame of (position, ``yaw`` (B,) rad)."""
    to_goal = rotate(goal - position, -yaw)
    return along_polyline(torch.stack([torch.zeros_like(to_goal), to_goal], dim=1), horizon, spacing)


def route_reference(route: torch.Tensor, extent: float, horizon: int, spacing: float) -> torch.Tensor:
    """(B, horizon, 2): ``spacing`` steps along the route cue, from the robot to its last point.

    ``route`` (B, R, 2) is the cue as ``data.inputs.PolicyInputs`` builds it: robot-frame points divided
    by ``extent`` = R * route_spacing metres."""
    points = route * extent
    return along_polyline(torch.cat([points.new_zeros(points.shape[0], 1, 2), points], dim=1), horizon, spacing)


def check_action_prior(prior: str, variant: str, uses_route_cue: bool, route_extent: float,
                       chunk_extent: float) -> None:
    """Raise a ValueError naming ``model.action_prior`` unless ``prior`` suits the policy: a known name, a given
    pose to place it at (not ``naive``), and for ``route`` a route cue (``uses_route_cue``) whose
    ``route_extent`` (metres, route_points x route_spacing) reaches the chunk's ``chunk_extent`` (metres)."""
    if prior not in PRIORS:
        raise ValueError(f"model.action_prior must be one of {PRIORS}, got {prior!r}")
    if prior != "none" and variant == "naive":
        raise ValueError("model.action_prior: the naive variant has no given pose to place a prior at; use none")
    if prior != "route":
        return
    if not uses_route_cue:
        raise ValueError("model.action_prior=route needs the route cue (model.inputs.condition=relative, "
                         "route_points > 0), which loc_diff masks unless it is planned on what the camera "
                         "saw (model.inputs.route_map=seen); use goal or none")
    if route_extent < chunk_extent:
        raise ValueError(f"model.action_prior=route: the route cue (route_points * route_spacing = "
                         f"{route_extent:g} m) must reach as far as the horizon "
                         f"(horizon * normalizer.spacing = {chunk_extent:g} m)")
