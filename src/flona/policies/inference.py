"""The inference side of a FloDiff policy: the networks in eval mode, the frames and floor plans encoded once
(tokens a rollout keeps), camera depths, and the action chunks sampled from the diffusion (``FloDiffPolicy``
mixes it in; the batch contract is ``policies.batch``'s)."""

from __future__ import annotations

import torch

from flona.networks.modes import evaluation_mode
from flona.policies.network import Encoded, FloDiffNet
from flona.policies.priors import rotate


class FloDiffInference:
    """Sampling and encoding for ``FloDiffPolicy``, which holds what these methods read: ``net`` / ``ema_net``,
    ``diffusion``, ``denoise``, ``normalizer``, ``depth_sensor``, ``horizon``, ``image_size``, ``pose_scale``,
    ``_sampling_counts`` and the input preparation (``_prepare``, ``_input_keys``, ``_encode``, ``prior``)."""

    def camera_depths(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) normalised current frames -> (N, sensor_columns) metres to the nearest obstacle per
        column, as the frozen ``depth_sensor`` reads them (the expectation of its bins)."""
        if self.depth_sensor is None:
            raise ValueError("this policy reads no camera depths (trained with model.depth_sensor=null)")
        return self.depth_sensor.column_depths_eval(self._checked_frames(frames)).float()

    @property
    def inference_net(self) -> FloDiffNet:
        """The EMA weights when EMA is enabled, else the live ones."""
        return self.ema_net if self.ema_net is not None else self.net

    def _sample(self, net: FloDiffNet, enc: Encoded, num_samples: int,
                generator: torch.Generator | list[torch.Generator] | None, prior: torch.Tensor | None = None):
        """Denoise ``num_samples`` chunks per sample -> (B, num_samples, H, 2) robot-frame metres, added to
        ``prior`` (B, H, 2) robot-frame metres when there is one (``generator``: see ``Diffusion.sample``)."""
        if self.denoise:
            x = self.diffusion.sample(net.unet, enc.cond, num_samples, self.horizon, generator)
            counts = torch.stack([torch.tensor(float(x.numel()), device=x.device),
                                  (x.abs() >= 1.0 - 1e-6).sum().float()])
            self._sampling_counts = counts if self._sampling_counts is None else self._sampling_counts + counts
        else:  # the residual head's mean alone (set_sampler with 0 steps)
            x = enc.cond.new_zeros(enc.cond.shape[0] * num_samples, self.horizon, 2)
        mean = net.chunk_mean(enc)
        if mean is not None:
            x = x + mean.repeat_interleave(num_samples, dim=0)
        chunk = self.normalizer.decode(x).view(enc.cond.shape[0], num_samples, self.horizon, 2)
        return chunk if prior is None else chunk + prior[:, None]

    @property
    def clamped_share(self) -> float | None:
        """Share of the values of every chunk sampled so far that the diffusion's clipping held at the bounds
        of [-1, 1] (a large share tells an action range too narrow for what the policy wants); None before any."""
        if self._sampling_counts is None:
            return None
        total, clamped = self._sampling_counts.tolist()
        return clamped / total

    def _inference(self):
        """The inference net in eval mode (``evaluation_mode``)."""
        return evaluation_mode(self.inference_net)

    def _checked_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """``frames`` as float32 after checking they are (N, 3, S, S)."""
        s = self.image_size
        if frames.ndim != 4 or tuple(frames.shape[1:]) != (3, s, s):
            raise ValueError(f"frames must have shape (N, 3, {s}, {s}), got {tuple(frames.shape)}")
        return frames.float()

    def encode_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) normalised frames -> (N, d_model) observation tokens, each frame encoded alone
        (stack C+1 of them, oldest first, as ``obs_tokens``). Float bits may differ with N (the kernels'
        blocking): encode in batches of one fixed N where bitwise repetition matters."""
        frames = self._checked_frames(frames)
        with self._inference() as net:
            return net.encode_frames(frames)

    def obstacle_depths(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) normalised frames -> (N, obstacle_columns) metres to the nearest obstacle along each
        column's ray, read by the obstacle head (``model.heads.obstacle_columns``, ``obstacle_input``)."""
        if not self.obstacle_columns:
            raise ValueError("this policy has no obstacle head (trained with model.heads.obstacle_columns=0)")
        frames = self._checked_frames(frames)
        with self._inference() as net:
            return net.obstacle_depths(frames)

    def encode_floor_plan(self, floor_plan: torch.Tensor, current_frame: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3, S, S) normalised floor plans [+ (B, 3, S, S) current frames, needed when
        ``plan_token_source`` is ``"rgb_and_plan"``] -> (B, d_model) ``plan_token``."""
        s = self.image_size
        if self.plan_token_source is None:
            raise ValueError("the loc_diff variant masks the floor plan: it has no floor-plan token")
        if self.plan_token_source == "rgb_and_plan" and current_frame is None:
            raise ValueError("model.floor_plan_input=rgb_and_plan: the floor-plan token needs the current frame")
        for name, x in (("floor_plan", floor_plan), ("current_frame", current_frame)):
            if x is not None and (x.ndim != 4 or tuple(x.shape[1:]) != (3, s, s)):
                raise ValueError(f"{name} must have shape (B, 3, {s}, {s}), got {tuple(x.shape)}")
        with self._inference() as net:
            current = current_frame.float() if self.plan_token_source == "rgb_and_plan" else None
            return net.encode_floor_plan(floor_plan.float(), current)

    def predict_action_chunk(self, batch: dict, num_samples: int = 1, average: bool = True,
                             generator: torch.Generator | list[torch.Generator] | None = None,
                             frame: str = "world") -> torch.Tensor:
        """Waypoints in metres: (B, H, 2), or (B, num_samples, H, 2) with ``average=False``.

        ``batch``: the contract above, with images or with their tokens (``obs_tokens``, ``plan_token``).
        ``generator``: CPU generator(s) of the diffusion noise, one for the batch or a list of B, one per
        sample (see ``_sample``); None uses the global RNG.

        ``frame="world"`` places the chunk at ``position`` and ``yaw`` of the batch (naive: at its own
        predicted pose, the yaw pointing at its predicted heading point); ``frame="robot"`` returns it in
        the robot frame (x ahead), which is what a robot executes whatever pose it believes it has.
        Runs the networks in eval mode whatever the module's mode, in inference mode.
        """
        if num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {num_samples}")
        if frame not in ("world", "robot"):
            raise ValueError(f"frame must be 'world' or 'robot', got {frame!r}")
        batch = self._prepare(batch, self._input_keys(training=False, batch=batch))
        with self._inference() as net:
            enc = self._encode(net, batch)
            chunk = self._sample(net, enc, num_samples, generator, self.prior(batch))
        if frame == "robot":
            return chunk.mean(dim=1) if average else chunk
        if enc.pose is not None:
            position, heading = enc.pose[:, :2] * self.pose_scale, enc.pose[:, 2:] * self.pose_scale
            yaw = torch.atan2(heading[:, 1] - position[:, 1], heading[:, 0] - position[:, 0])
        else:
            position, yaw = batch["position"], batch["yaw"]
        if average:
            chunk = chunk.mean(dim=1)
            return rotate(chunk, yaw) + position[:, None]
        return rotate(chunk, yaw) + position[:, None, None]

    def predict_step(self, batch: dict, batch_idx: int, dataloader_idx: int = 0) -> torch.Tensor:
        return self.predict_action_chunk(batch)
