"""A FloDiff batch: its contract, and the checks it passes before the networks see it.

Batch contract (B = batch, C = context_size, S = image_size, H = horizon, R = route points), as built by
``flona.data.inputs.PolicyInputs`` for training and rollouts alike:
  obs_images (B, C+1, 3, S, S) normalised frames, oldest first; floor_plan (B, 3, S, S);
  position (B, 2) world metres; yaw (B,) rad; heading_point (B, 2) world metres; goal (B, 2) world metres;
  goal_vector (B, 3) and route (B, R, 2) robot-frame, scaled to about 1 (``inputs.condition=relative``);
  plan_rays (B, P) in [0, 1], the floor plan's walls round the robot (``inputs.plan_rays``, relative only);
  waypoints (B, H, 2) robot-frame metres (training / validation); distance (B,) label units (frames);
  obstacle_depths (B, N) metres to the nearest obstacle along each of the current frame's N columns, capped at
  the sensor's range (training / validation, with the obstacle head: ``model.heads.obstacle_columns``).
With a depth sensor (``model.depth_sensor``) the policy reads the current frame's column depths itself from
obs_images; with tokens instead of images it takes them as
  camera_depths (B, K) metres from ``camera_depths`` on the current frames (K = the sensor's columns).
Inference (``predict_action_chunk``) also takes the images' encodings instead of the images, so that a
closed loop encodes each frame once while it stays in the context window and the floor plan once per scene:
  obs_tokens (B, C+1, d_model) from ``encode_frames`` (in place of obs_images);
  plan_token (B, d_model) from ``encode_floor_plan`` (in place of floor_plan; needed with obs_tokens when
  the token depends on the current frame, ``floor_plan_input=rgb_and_plan``).
"""

from __future__ import annotations

import torch


def batch_shapes(b: int, context_size: int, image_size: int, horizon: int, d_model: int,
                 route_points: int, obstacle_columns: int = 0, sensor_columns: int = 0,
                 plan_rays: int = 0) -> dict[str, tuple[int, ...]]:
    """The shape of every key a policy may read, for a batch of ``b``."""
    s, t = image_size, context_size + 1
    return {"obs_images": (b, t, 3, s, s), "floor_plan": (b, 3, s, s), "obs_tokens": (b, t, d_model),
            "plan_token": (b, d_model), "position": (b, 2), "yaw": (b,), "heading_point": (b, 2),
            "goal": (b, 2), "waypoints": (b, horizon, 2), "distance": (b,), "goal_vector": (b, 3),
            "route": (b, route_points, 2), "obstacle_depths": (b, obstacle_columns),
            "camera_depths": (b, sensor_columns), "plan_rays": (b, plan_rays)}


def checked_batch(batch: dict, keys: list[str], shapes: dict[str, tuple[int, ...]]) -> dict[str, torch.Tensor]:
    """The ``keys`` of ``batch`` as float32; a ValueError names a missing key, a wrong shape (against
    ``shapes``) or NaN / infinite values (one device sync for all keys)."""
    for key in keys:
        if key not in batch:
            raise ValueError(f"batch lacks {key!r} (has {sorted(batch)})")
    for key in keys:
        if tuple(batch[key].shape) != shapes[key]:
            raise ValueError(f"batch[{key!r}] must have shape {shapes[key]}, got {tuple(batch[key].shape)}")
    out = {key: batch[key].float() for key in keys}
    finite = torch.stack([torch.isfinite(out[key]).all() for key in keys])
    if not bool(finite.all()):
        bad = [key for key, ok in zip(keys, finite.tolist()) if not ok]
        raise ValueError(f"batch {bad} hold NaN or infinite values")
    return out
