"""FloDiff: the floor-plan conditioned diffusion policy (Naive-FloDiff, Loc-FloDiff, Loc-Diff by ``variant``).

The batch it reads (images or their tokens, pose, goal, route cue; shapes and units): ``policies.batch``.
Conditioning (``inputs.condition``): ``absolute`` (the paper) puts [position, goal, heading point] in
``pose_scale`` units into c_t; ``relative`` puts the goal in the robot frame and the floor-plan route ahead.
Variants: ``naive`` predicts its pose with f_p and conditions on that prediction (absolute only); ``loc``
conditions on the given pose; ``loc_diff`` masks everything that comes from the floor plan (its token and
the route cue).
Camera depths (``depth_sensor``, a ``+experiment=obstacle_depth`` checkpoint, relative only): the frozen sensor
reads the current frame's distance to the nearest obstacle per image column, and those distances join the
relative condition, in training and rollouts alike (``camera_depths``), so the denoiser sees what the camera
shows of the furniture as plainly as it sees the route.
Action prior (``action_prior``, ``policies.priors``): none (the paper) denoises the waypoints themselves;
``goal`` / ``route`` denoise their residual to the straight line to the goal / to the floor-plan route cue.
Residual head (``heads.residual``): a regression of the normalised chunk's mean from c_t (or from the relative
condition's raw features, ``heads.residual_input``), trained on its squared error; the diffusion then denoises
what the expert adds to that mean, and a sample is the mean plus it.
Training and validation live here; sampling and encoding for rollouts in ``policies.inference``.
Validation ADE/FDE compare the sampled chunk with the expert waypoints in the robot frame, i.e. the
action itself (for loc variants the same distances as in the world frame; naive's world placement would
add its pose error, reported separately as val/pose_error).
"""

from __future__ import annotations

import copy
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, ListConfig, OmegaConf

from flona.config import to_dataclass
from flona.data.inputs import InputConfig
from flona.lr_schedules import check_lr_schedule, with_lr_schedule
from flona.policies.batch import batch_shapes, checked_batch
from flona.policies.depth_sensor import depth_features, load_depth_sensor
from flona.policies.ema import update_ema
from flona.policies.inference import FloDiffInference
from flona.policies.network import Encoded, FloDiffNet
from flona.policies.normalizer import ActionNormalizer
from flona.policies.priors import (check_action_prior, route_reference, straight_ahead_reference,
                                 straight_line_reference)
from flona.policies.sampling import Diffusion
from flona.policies.settings import (DiffusionConfig, EMAConfig, EncoderConfig, FusionConfig, HeadsConfig,
                                     LossWeights, LRSchedulerConfig, NormalizerConfig, OptimizerConfig, UNetConfig)

VARIANTS = ("naive", "loc", "loc_diff")


def _plain(value: Any) -> Any:
    """Hydra/OmegaConf nodes -> plain Python containers (so checkpoints hold no pickled config objects)."""
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    return value


class FloDiffPolicy(FloDiffInference, L.LightningModule):
    """FloDiff as a LightningModule: ``forward(batch) -> (loss, info)``, ``predict_action_chunk(batch)``.

    Every sub-config is a dict (config keys are checked against the dataclasses above, unknown keys
    raise a ValueError naming them). The action normaliser and the EMA weights are part of the state dict.
    """

    def __init__(self, variant: str = "loc", context_size: int = 3, horizon: int = 32, image_size: int = 96,
                 d_model: int = 256, floor_plan_input: str = "plan", pose_scale: float = 0.045,
                 encoder: dict | None = None, fusion: dict | None = None, unet: dict | None = None,
                 heads: dict | None = None, normalizer: dict | None = None, diffusion: dict | None = None,
                 loss_weights: dict | None = None, optimizer: dict | None = None, lr_scheduler: dict | None = None,
                 ema: dict | None = None, inputs: dict | None = None, action_prior: str = "none",
                 val_num_samples: int = 1, val_seed: int = 0, depth_sensor: str | None = None):
        super().__init__()
        hparams = {k: _plain(v) for k, v in locals().items() if k not in ("self", "__class__")}
        self.save_hyperparameters(hparams)
        if variant not in VARIANTS:
            raise ValueError(f"model.variant must be one of {VARIANTS}, got {variant!r}")
        if pose_scale <= 0:
            raise ValueError(f"model.pose_scale must be positive, got {pose_scale}")
        self.variant = variant
        self.context_size, self.horizon, self.image_size = context_size, horizon, image_size
        self.pose_scale = pose_scale
        self.val_num_samples, self.val_seed = val_num_samples, val_seed
        cfg = {name: to_dataclass(cls, hparams[name], f"model.{name}") for name, cls in [
            ("encoder", EncoderConfig), ("fusion", FusionConfig), ("unet", UNetConfig), ("heads", HeadsConfig),
            ("normalizer", NormalizerConfig), ("diffusion", DiffusionConfig), ("loss_weights", LossWeights),
            ("optimizer", OptimizerConfig), ("lr_scheduler", LRSchedulerConfig), ("ema", EMAConfig)]}
        self.inputs_cfg: InputConfig = to_dataclass(InputConfig, hparams["inputs"], "model.inputs")
        if variant == "naive" and self.inputs_cfg.condition != "absolute":
            raise ValueError("model.inputs.condition: the naive variant predicts its own pose and conditions on it "
                             "in world coordinates; use model.inputs.condition=absolute")
        self.normalizer_cfg: NormalizerConfig = cfg["normalizer"]
        if not 0.0 <= self.normalizer_cfg.fit_quantile < 0.5:
            raise ValueError(f"model.normalizer.fit_quantile must be in [0, 0.5), "
                             f"got {self.normalizer_cfg.fit_quantile}")
        self.action_prior = action_prior
        c = self.inputs_cfg
        check_action_prior(action_prior, variant, self.uses_route_cue, c.route_points * c.route_spacing,
                           horizon * self.normalizer_cfg.spacing)
        self.diffusion_cfg: DiffusionConfig = cfg["diffusion"]
        self.weights: LossWeights = cfg["loss_weights"]
        if self.weights.deviation and action_prior == "none":
            raise ValueError(f"model.loss_weights.deviation={self.weights.deviation} needs a prior to deviate from "
                             f"(model.action_prior route or goal), got {action_prior!r}")
        self.optimizer_cfg: OptimizerConfig = cfg["optimizer"]
        self.lr_scheduler_cfg: LRSchedulerConfig = cfg["lr_scheduler"]
        self.ema_cfg: EMAConfig = cfg["ema"]
        check_lr_schedule(self.lr_scheduler_cfg.name, "model.lr_scheduler.name")
        multiple = 2 ** (len(cfg["unet"].down_dims) - 1)
        if horizon % multiple:
            raise ValueError(f"model.horizon {horizon} must be divisible by {multiple} (U-Net down_dims)")

        self.obstacle_columns = cfg["heads"].obstacle_columns  # > 0: training batches carry obstacle_depths
        # frozen, not in self.net: never trained here
        self.depth_sensor = (None if depth_sensor is None else
                             load_depth_sensor(depth_sensor, image_size, self.inputs_cfg.condition))
        self.net = FloDiffNet(variant, context_size, d_model, floor_plan_input,
                              cfg["encoder"], cfg["fusion"], cfg["unet"], cfg["heads"], self.relative_features,
                              horizon)
        self.ema_net = copy.deepcopy(self.net).requires_grad_(False) if self.ema_cfg.enabled else None
        n = self.normalizer_cfg
        self.normalizer = ActionNormalizer(n.spacing, n.low, n.high)
        self.diffusion = Diffusion(self.diffusion_cfg)
        self._sampling_counts = None  # (values sampled, values at the clip's bounds), summed on the device
        self.denoise = True  # False: a chunk is the residual head's mean alone (set_sampler's 0 steps)

    def set_sampler(self, inference: str | None = None, num_inference_steps: int | None = None,
                    keys: tuple[str, str] = ("model.diffusion.inference", "model.diffusion.num_inference_steps")):
        """Sample with ``inference`` (ddpm | ddim) in ``num_inference_steps`` steps from now on (None: keep the
        current one); the weights are the same, only the reverse process changes. ``keys`` name the
        settings in errors. The scheduler's timesteps are computed here, once. 0 steps: no denoising, every
        chunk is the residual head's mean (``heads.residual`` only); a later number of steps denoises again."""
        if num_inference_steps == 0:
            if self.net.residual_head is None:
                raise ValueError(f"{keys[1]}=0 (no denoising) needs the residual head's mean: a checkpoint trained "
                                 "with model.heads.residual=true")
            self.denoise, num_inference_steps = False, None
        elif num_inference_steps is not None:
            self.denoise = True
        self.diffusion_cfg = self.diffusion.set_sampler(inference, num_inference_steps, keys)

    @property
    def sensor_columns(self) -> int:
        """How many column depths the condition holds (0: no depth sensor)."""
        return 0 if self.depth_sensor is None else int(self.depth_sensor.hparams.num_columns)

    @property
    def sample_scheduler(self):
        """The reverse process's scheduler (its ``timesteps`` are the denoising steps of a sample)."""
        return self.diffusion.sampler

    # ---------------------------------------------------------------- inputs

    def _prepare(self, batch: dict, keys: list[str]) -> dict:
        """The ``keys`` of ``batch`` as float32, after checking their shapes and values (``policies.batch``)."""
        b = batch[keys[0]].shape[0] if keys[0] in batch else 0
        shapes = batch_shapes(b, self.context_size, self.image_size, self.horizon, self.hparams.d_model,
                              self.inputs_cfg.route_points, self.obstacle_columns, self.sensor_columns,
                              self.inputs_cfg.plan_rays)
        return checked_batch(batch, keys, shapes)

    @property
    def uses_route_cue(self) -> bool:
        """Whether the route cue is an input: it comes from the floor plan, which loc_diff masks, unless it is
        planned on what the camera saw alone (``inputs.route_map=seen``)."""
        c = self.inputs_cfg
        return c.uses_route and (self.variant != "loc_diff" or c.route_map == "seen")

    @property
    def uses_plan_rays(self) -> bool:
        """Whether the floor plan's walls round the robot are an input (loc_diff masks the floor plan)."""
        c = self.inputs_cfg
        return c.condition == "relative" and c.plan_rays > 0 and self.variant != "loc_diff"

    @property
    def relative_features(self) -> int:
        """Width of the relative condition (0: absolute): the goal vector, unless masked the route and the plan
        rays, and the camera depths with a depth sensor."""
        c = self.inputs_cfg
        if c.condition != "relative":
            return 0
        return (3 + (2 * c.route_points if self.uses_route_cue else 0) + (c.plan_rays if self.uses_plan_rays else 0)
                + self.sensor_columns)

    @property
    def plan_token_source(self) -> str | None:
        """What the floor-plan token depends on: None (loc_diff masks it), ``"plan"`` (the floor plan alone:
        one token per scene) or ``"rgb_and_plan"`` (the floor plan and the current frame)."""
        return None if self.variant == "loc_diff" else self.hparams.floor_plan_input

    def _input_keys(self, training: bool, batch: dict | None = None) -> list[str]:
        """The batch keys to read; at inference ``batch``'s precomputed tokens replace the images."""
        tokens = not training and "obs_tokens" in batch
        keys = ["obs_tokens" if tokens else "obs_images", "goal"]
        if self.plan_token_source is not None:
            if not training and "plan_token" in batch:
                keys.append("plan_token")
            elif tokens and self.plan_token_source == "rgb_and_plan":
                raise ValueError("batch has 'obs_tokens' but no 'plan_token': with model.floor_plan_input="
                                 "rgb_and_plan the floor-plan token needs the current frame; give "
                                 "plan_token = encode_floor_plan(floor_plan, current_frame)")
            else:
                keys.append("floor_plan")
        if self.variant != "naive" or training:
            keys += ["position", "yaw", "heading_point"]
        if self.relative_features:
            keys.append("goal_vector")
        if self.uses_route_cue and self.relative_features:
            keys.append("route")
        if self.uses_plan_rays:
            keys.append("plan_rays")
        if self.sensor_columns and tokens:
            keys.append("camera_depths")
        if training:
            keys += ["waypoints", "distance"] + (["obstacle_depths"] if self.obstacle_columns else [])
        return keys

    def _encode(self, net: FloDiffNet, batch: dict) -> Encoded:
        """c_t of a prepared batch: images encoded here unless their tokens came with it."""
        tokens = batch.get("obs_tokens")
        if tokens is None:
            tokens = net.obs_encoder(batch["obs_images"])
        plan_token = batch.get("plan_token")
        if plan_token is None and self.plan_token_source is not None:
            current = batch["obs_images"][:, -1] if self.plan_token_source == "rgb_and_plan" else None
            plan_token = net.encode_floor_plan(batch["floor_plan"], current)
        if self.relative_features:
            parts = [batch["goal_vector"]] + ([batch["route"].flatten(1)] if "route" in batch else [])
            parts += [batch["plan_rays"]] if "plan_rays" in batch else []
            if self.sensor_columns:
                depths = batch.get("camera_depths")
                if depths is None:
                    depths = self.camera_depths(batch["obs_images"][:, -1])
                parts.append(depth_features(depths, self.inputs_cfg.seen_range))
            return net.encode(tokens, plan_token, None, None, torch.cat(parts, dim=1))
        given_pose = None
        if self.variant != "naive":
            given_pose = torch.cat([batch["position"], batch["heading_point"]], dim=1) / self.pose_scale
        return net.encode(tokens, plan_token, batch["goal"] / self.pose_scale, given_pose)

    def prior(self, batch: dict) -> torch.Tensor | None:
        """(B, H, 2) robot-frame metres the policy refines (``model.action_prior``), None for none."""
        spacing = self.normalizer_cfg.spacing
        if self.action_prior == "goal":
            return straight_line_reference(batch["position"], batch["yaw"], batch["goal"], self.horizon, spacing)
        if self.action_prior == "route":
            return self.route_chunk(batch)
        return None

    def route_chunk(self, batch: dict) -> torch.Tensor:
        """(B, H, 2) robot-frame metres: the chunk's steps along the batch's route cue (what the route follower
        drives)."""
        c = self.inputs_cfg
        return route_reference(batch["route"], c.route_points * c.route_spacing, self.horizon,
                               self.normalizer_cfg.spacing)

    def fit_normalizer(self, labels: dict) -> None:
        """Set the action range from training labels, ``fit_margin`` wider: ``labels["waypoints"]`` (N, H, 2)
        robot-frame metres, with the keys the action prior reads (``training_labels`` of the DataModule);
        the range is that of the residual to the prior, between its ``fit_quantile`` and 1 - ``fit_quantile``
        quantiles (rare large steps would otherwise squeeze the typical ones into a sliver of [-1, 1])."""
        n = self.normalizer_cfg
        waypoints = labels["waypoints"].float()
        prior = self.prior({k: v.float() for k, v in labels.items()})
        self.normalizer.fit(waypoints if prior is None else waypoints - prior, n.fit_quantile, n.fit_margin)

    # ---------------------------------------------------------------- training

    def _losses(self, net: FloDiffNet, batch: dict, enc: Encoded, prior: torch.Tensor | None,
                generator: torch.Generator | None = None):
        """Losses of a prepared batch; ``prior`` is ``self.prior(batch)`` (computed once by the caller)."""
        actions = self.normalizer.encode(batch["waypoints"] if prior is None else batch["waypoints"] - prior)
        b = actions.shape[0]
        if generator is None:
            noise = torch.randn_like(actions)
            steps = torch.randint(0, self.diffusion_cfg.num_train_timesteps, (b,), device=actions.device)
        else:  # validation: the same noise and steps every time, whatever the device
            noise = torch.randn(actions.shape, generator=generator).to(actions)
            steps = torch.randint(0, self.diffusion_cfg.num_train_timesteps, (b,), generator=generator)
            steps = steps.to(actions.device)
        w = self.weights
        mean = net.chunk_mean(enc)  # (B, H, 2) normalised, or None
        target = actions if mean is None else actions - mean.detach()  # the head's error is its own loss's
        noisy = self.diffusion.noise.add_noise(target, noise, steps)
        per_sample = F.mse_loss(net.unet(noisy, steps, enc.cond), noise, reduction="none").mean(dim=(1, 2))  # (B,)
        diffusion = per_sample.mean()
        weighted = diffusion
        if w.deviation:  # a weighted mean: the loss keeps its scale
            weight = 1.0 + w.deviation * (batch["waypoints"] - prior).norm(dim=-1).amax(dim=1)  # (B,)
            weighted = (weight * per_sample).sum() / weight.sum()
        predicted_distance = net.distance_head(enc.cond).squeeze(-1)
        distance = F.mse_loss(predicted_distance, batch["distance"])
        loss = w.diffusion * weighted + w.distance * distance
        info = {"diffusion_loss": diffusion.detach(), "distance_loss": distance.detach(),
                "clamped_share": self.normalizer.clamped_share(actions).detach(),
                "distance_error": (predicted_distance - batch["distance"]).abs().mean().detach()}
        if mean is not None:
            residual = F.mse_loss(mean, actions)
            loss = loss + w.residual * residual
            info["residual_loss"] = residual.detach()
        if net.obstacle_head is not None:
            predicted = net.obstacle_depths(batch["obs_images"][:, -1], enc.tokens[:, -1])
            obstacle = (predicted - batch["obstacle_depths"]).abs().mean()
            loss = loss + w.obstacle * obstacle
            info["obstacle_l1"] = obstacle.detach()
        if enc.pose is not None:
            target = torch.cat([batch["position"], batch["heading_point"]], dim=1) / self.pose_scale
            pose = F.mse_loss(enc.pose, target)
            loss = loss + w.pose * pose
            error = (enc.pose[:, :2] - target[:, :2]).norm(dim=-1).mean() * self.pose_scale
            info.update(pose_loss=pose.detach(), pose_error=error.detach())
        info["loss"] = loss.detach()
        return loss, info

    def forward(self, batch: dict, generator: torch.Generator | None = None
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Training loss of a batch (the contract above) and a dict of detached components.

        ``generator`` (CPU) draws the diffusion noise and steps reproducibly; None uses the global RNG.
        """
        batch = self._prepare(batch, self._input_keys(training=True))
        return self._losses(self.net, batch, self._encode(self.net, batch), self.prior(batch), generator)

    def on_train_start(self) -> None:
        """The action range the training runs with, to every logger (``normalizer/low_x`` ...)."""
        n = self.normalizer
        values = {f"normalizer/{bound}_{axis}": float(getattr(n, bound)[i])
                  for bound in ("low", "high") for i, axis in enumerate("xy")}
        for logger in self.loggers:
            logger.log_metrics(values, step=self.global_step)

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        loss, info = self(batch)
        b = batch["obs_images"].shape[0]
        self.log("train/loss", info.pop("loss"), batch_size=b, prog_bar=True)
        self.log_dict({f"train/{k}": v for k, v in info.items()}, batch_size=b)
        return loss

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        if self.ema_net is not None:
            update_ema(self.ema_net, self.net, self.ema_cfg, self.global_step)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        batch = self._prepare(batch, self._input_keys(training=True))
        net = self.inference_net
        generator = torch.Generator().manual_seed(self.val_seed + batch_idx)
        enc = self._encode(net, batch)
        prior = self.prior(batch)
        _, info = self._losses(net, batch, enc, prior, generator)
        sampled = self._sample(net, enc, self.val_num_samples, generator, prior).mean(dim=1)
        expert = batch["waypoints"]  # (B, H, 2) robot frame, as sampled
        spacing = float(self.normalizer.spacing)
        references = {"": sampled,
                      "straight_": straight_line_reference(batch["position"], batch["yaw"], batch["goal"],
                                                           self.horizon, spacing),
                      "ahead_": straight_ahead_reference(expert.shape[0], self.horizon, spacing, expert)}
        if "route" in batch:  # following the floor-plan route: what planning on the floor plan does
            references["route_"] = prior if self.action_prior == "route" else self.route_chunk(batch)
        mean = net.chunk_mean(enc)
        if mean is not None:  # the residual head alone, without the diffusion's samples
            decoded = self.normalizer.decode(mean)
            references["head_"] = decoded if prior is None else decoded + prior
        metrics = {k: info[k] for k in ("diffusion_loss", "distance_error", "clamped_share")}
        metrics.update({k: info[k] for k in ("pose_error", "obstacle_l1", "residual_loss") if k in info})
        for name, pred in references.items():
            error = (pred - expert).norm(dim=-1)  # (B, H) metres
            metrics[f"{name}ade"], metrics[f"{name}fde"] = error.mean(), error[:, -1].mean()
        self.log_dict({f"val/{k}": v for k, v in metrics.items()}, batch_size=expert.shape[0], sync_dist=True)

    def configure_optimizers(self):
        o = self.optimizer_cfg
        optimizer = torch.optim.AdamW(self.net.parameters(), lr=o.lr, weight_decay=o.weight_decay,
                                      betas=tuple(o.betas), fused=o.fused)
        s = self.lr_scheduler_cfg
        return with_lr_schedule(optimizer, self, s.name, s.warmup_epochs, s.min_lr_ratio,
                                key="model.lr_scheduler.name")
