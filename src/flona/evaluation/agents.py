"""Agents for rollouts: batched planners from observations to world-frame waypoints.

An agent's plan for an observation is a (N, 2) array of the next positions in world metres, in the
frame of the observation's pose estimate (the rollout executes it relative to the robot).
"""

from __future__ import annotations

from collections import deque
from typing import Protocol

import cv2
import numpy as np
import torch
from scipy import ndimage

from flona.data.inputs import InputConfig, PolicyInputs
from flona.evaluation.route_memory import ObstacleSensor, RouteMemory, bump_position, waypoints_beyond_view
from flona.evaluation.rollout import Observation
from flona.networks.modes import evaluation_mode
from flona.planning.grid import GridRegions, PlanningGrid, free_space
from flona.planning.paths import plan_path, resample


class Agent(Protocol):
    context_size: int  # past frames wanted with each observation (Observation.recent_frames)
    uses_images: bool  # whether frames are rendered for it at all
    # optional ``frames_between``: frames of the passed waypoints wanted with each observation (Observation.between)

    def plan(self, observations: list[Observation]) -> list[np.ndarray]:
        """One (N, 2) world-metre plan per observation, in one call for the whole batch."""

    def forget(self, key: int) -> None:
        """The episode ``key`` has ended: drop what is kept for it."""


def _floor_plan_regions(floor_plan: np.ndarray, frame, radius: float, cell: float) -> GridRegions:
    """A planning grid on a floor plan shrunk by the robot radius and its 4-connected regions (what A* can
    reach without cutting corners)."""
    grid = PlanningGrid.from_free_space(free_space(floor_plan, radius, frame.resolution), frame, cell)
    return GridRegions(grid, ndimage.label(grid.free)[0])


class LocAStarAgent:
    """Loc-A*: A* on the floor plan (walls only: it does not know the furniture) shrunk by the robot
    radius, from the pose estimate to the goal, re-planned at every call. The path is resampled every
    ``spacing`` metres and the next ``horizon`` points returned (the goal repeated when it is closer).

    An estimate or goal off the free space is moved to the nearest free cell of the goal's region first
    (a noisy pose may lie in a wall or outside the building); the path still starts at the estimate.

    With ``bump_radius`` > 0 it has a bump memory as the route-cue agents do (``RouteMemory``'s rule for where a
    bump lies), but as A* knows no costs, the floor plan loses a disc of ``bump_radius`` around each bump of the
    episode (where that cuts the goal off, the pose is moved to the nearest free cell of the goal's region, as
    above).
    """

    context_size = 0
    uses_images = False

    def __init__(self, robot_radius: float = 0.18, cell: float = 0.05, spacing: float = 0.045,
                 horizon: int = 32, smooth: bool = True, bump_radius: float = 0.0):
        if robot_radius < 0 or cell <= 0 or spacing <= 0 or horizon < 1 or bump_radius < 0:
            raise ValueError(f"LocAStarAgent: robot_radius >= 0, cell > 0, spacing > 0, horizon >= 1 and "
                             f"bump_radius >= 0 required, got {robot_radius}, {cell}, {spacing}, {horizon}, "
                             f"{bump_radius}")
        self.radius, self.cell, self.spacing, self.horizon, self.smooth = robot_radius, cell, spacing, horizon, smooth
        self.bump_radius = bump_radius
        self._regions: dict[str, GridRegions] = {}
        self._bumped: dict[int, tuple[list[np.ndarray], GridRegions]] = {}  # episode -> bumps, regions without them

    def _regions_of(self, obs: Observation) -> GridRegions:
        if obs.new_episode:
            self.forget(obs.key)
        if obs.scene not in self._regions:
            self._regions[obs.scene] = _floor_plan_regions(obs.floor_plan, obs.map_frame, self.radius, self.cell)
        bump = bump_position(obs, self.radius) if self.bump_radius > 0 else None
        if bump is not None:
            bumps = self._bumped.get(obs.key, ([], None))[0]
            bumps.append(bump)
            frame = obs.map_frame
            fine = self._regions[obs.scene].grid.fine.astype(np.uint8)
            for bump in bumps:
                col, row = np.round(frame.world_to_pixel(bump)).astype(int)
                cv2.circle(fine, (int(col), int(row)), int(round(self.bump_radius / frame.resolution)), 0, -1)
            grid = PlanningGrid.from_free_space(fine > 0, frame, self.cell)
            self._bumped[obs.key] = (bumps, GridRegions(grid, ndimage.label(grid.free)[0]))
        return self._bumped[obs.key][1] if obs.key in self._bumped else self._regions[obs.scene]

    def path(self, obs: Observation) -> np.ndarray:
        """(N, 2) metres from the estimate to the goal."""
        g = self._regions_of(obs)
        goal_cell = g.nearest(obs.goal, 0)
        start_cell = g.nearest(obs.position, int(g.labels[goal_cell]))
        start = obs.position if g.grid.to_cell(obs.position) == start_cell else g.grid.cell_centers([start_cell])[0]
        goal = obs.goal if g.grid.to_cell(obs.goal) == goal_cell else g.grid.cell_centers([goal_cell])[0]
        path = plan_path(g.grid, start, goal, smooth=self.smooth)
        return np.concatenate([obs.position[None], path, obs.goal[None]])

    def plan(self, observations: list[Observation]) -> list[np.ndarray]:
        plans = []
        for obs in observations:
            points = resample(self.path(obs), self.spacing)[1: self.horizon + 1]
            if len(points) == 0:
                points = obs.goal[None]
            pad = np.repeat(points[-1:], self.horizon - len(points), axis=0)
            plans.append(np.concatenate([points, pad]))
        return plans

    def forget(self, key: int) -> None:
        self._bumped.pop(key, None)


def look_first(plan: np.ndarray, position: np.ndarray, yaw: float, half_view: float, ahead: float = 0.3,
               step: float = 0.002) -> np.ndarray:
    """``plan`` ((N, 2) world metres) unless the way it leads (its point ``ahead`` metres along) lies outside the
    camera's view (more than ``half_view`` radians from the heading): then N steps of ``step`` metres towards
    it, which turn the robot (its heading follows its motion) so that the next frame looks where it will go."""
    reach = np.linalg.norm(plan - position, axis=1)
    target = plan[min(int(np.searchsorted(reach, ahead)), len(plan) - 1)] - position
    bearing = float(np.arctan2(target[1], target[0]))
    if np.hypot(*target) < 1e-6 or abs(np.remainder(bearing - yaw + np.pi, 2 * np.pi) - np.pi) <= half_view:
        return plan
    direction = np.array([np.cos(bearing), np.sin(bearing)])
    return position + step * np.arange(1, len(plan) + 1)[:, None] * direction


class RouteAgent:
    """The route cue driven as it is, with no network: ``horizon`` steps of ``spacing`` metres along the
    floor-plan route that the policies' route cue is built from (``PolicyInputs``, the same settings),
    with the same route memory (bumps; sightings with a ``sensor``). It is what a route-prior policy does
    with a zero residual, so it tells what the learned part adds; unlike Loc-A* its route keeps
    ``route_clearance`` from walls."""

    context_size = 0

    def __init__(self, inputs: InputConfig, horizon: int = 32, spacing: float = 0.045, bump_radius: float = 0.0,
                 bump_weight: float = 50.0, sensor: ObstacleSensor | None = None, look_first_view: float | None = None,
                 memory: dict | None = None):
        if not inputs.uses_route:
            raise ValueError("RouteAgent needs the route cue: model.inputs.condition=relative, route_points > 0")
        if horizon < 1 or spacing <= 0:
            raise ValueError(f"RouteAgent: horizon >= 1 and spacing > 0 required, got {horizon}, {spacing}")
        self.inputs = PolicyInputs(inputs, image_size=16)
        self.horizon, self.spacing = horizon, spacing
        self.memory = RouteMemory(self.inputs, bump_radius, bump_weight, sensor, **(memory or {}))
        self.frames_between = self.memory.frames_between
        self.uses_images = bool(getattr(sensor, "uses_images", False))
        self.look_first_view = look_first_view  # degrees of view: turn to look before moving out of it (None: off)

    def plan(self, observations: list[Observation]) -> list[np.ndarray]:
        from flona.policies.priors import rotate, route_reference

        c, plans = self.inputs.cfg, []
        for o, grid in zip(observations, self.memory.route_grids(observations)):
            cue = self.inputs.route(o.scene, o.floor_plan, o.map_frame, o.position, o.yaw, o.goal, grid)
            local = route_reference(torch.from_numpy(cue)[None].double(), c.route_points * c.route_spacing,
                                    self.horizon, self.spacing)
            world = rotate(local, torch.tensor([o.yaw], dtype=torch.float64))[0].numpy() + o.position
            if self.look_first_view:
                world = look_first(world, o.position, o.yaw, np.radians(self.look_first_view) / 2)
            plans.append(world)
        return plans

    def forget(self, key: int) -> None:
        self.memory.forget(key)


class FloDiffAgent:
    """A FloDiff policy as an agent: builds the policy's inputs with the same ``PolicyInputs`` as its
    training samples (settings from the checkpoint, ``policy.inputs_cfg``), calls
    ``policy.predict_action_chunk(batch, num_samples=..., generator=[one per row], frame="robot")``
    ((B, H_p, 2) robot-frame metres) and places the chunk at the observation's pose estimate.

    Work done once: each frame is encoded once (``policy.encode_frames``), when it arrives, and its token
    kept per episode while it is among the last ``context_size + 1`` (oldest first; at the start of an
    episode the oldest is repeated, as the training samples do); the floor-plan token is encoded once per
    scene where it depends on the floor plan alone (``policy.plan_token_source == "plan"``), per plan where
    it also depends on the current frame (``"rgb_and_plan"``). The batch carries the tokens
    (``obs_tokens``, ``plan_token``) instead of the images. Tokens come from the policy's weights when
    they are computed: make a new agent after the weights change.
    With ``restart_after_turn`` the context starts anew after a recovery turn, as the off-path training
    samples start at their turned pose.

    ``bump_radius`` > 0 (bumps) and a ``sensor`` (sightings) give route-cue policies a ``RouteMemory``
    (``memory``: its other keyword options).

    ``sample_choice``: ``mean`` averages the ``num_samples`` chunks; ``clear`` (needs a ``sensor``) averages
    only those with the fewest waypoints past the free space the current frame shows
    (``waypoints_beyond_view``, ``clear_margin`` metres short of what each column saw): where the samples
    split round an obstacle, the mean of both sides would run into it.

    ``bump_veto`` (needs bump memory): samples with a waypoint within ``bump_radius`` of a place the robot
    bumped into are dropped before the choice; where none is left the plan is the route cue itself
    (``policy.route_chunk``), which the memory turns round the bumps. The training data holds no states
    pressed against furniture, and there the network's samples can lead back into what the robot touches.

    Reproducibility: each observation's diffusion noise comes from a CPU generator seeded with its ``seed``,
    and the policy always runs on batches of exactly ``policy_batch_size`` rows: the plans on observations
    (the last batch padded with copies of the last observation) and the encoders on the new frames (the
    last batch padded with copies of the last frame). Batched float arithmetic differs in the last bits
    between batch shapes (the kernels pick their blocking by shape), and a closed loop turns such bits into
    different trajectories; with one fixed shape a plan depends only on its own observation and seed, not
    on how many observations came in the call, which, or in which row. Keep ``policy_batch_size`` a multiple
    of 8: the CPU kernels treat the last rows of other sizes differently (measured on the tiny test models).
    """

    uses_images = True

    def __init__(self, policy, context_size: int = 3, image_size: int = 96, num_samples: int = 30,
                 device: torch.device | str | None = None, policy_batch_size: int = 16,
                 restart_after_turn: bool = True, bump_radius: float = 0.0, bump_weight: float = 50.0,
                 sensor: ObstacleSensor | None = None, look_first_view: float | None = None,
                 memory: dict | None = None, sample_choice: str = "mean", clear_margin: float = 0.18,
                 bump_veto: bool = False):
        if sample_choice not in ("mean", "clear"):
            raise ValueError(f"evaluation.sample_choice must be 'mean' or 'clear', got {sample_choice!r}")
        if sample_choice == "clear" and sensor is None:
            raise ValueError("evaluation.sample_choice=clear reads the free space from an obstacle sensor: set "
                             "evaluation.obstacles.sensor")
        if bump_veto and not bump_radius > 0:
            raise ValueError("evaluation.bump_veto drops samples that lead into remembered bumps: it needs bump "
                             f"memory (evaluation.bump_radius > 0, got {bump_radius})")
        if context_size < 0 or image_size < 16 or num_samples < 1 or policy_batch_size < 1:
            raise ValueError(f"FloDiffAgent: context_size >= 0, image_size >= 16, num_samples >= 1 and "
                             f"policy_batch_size >= 1 required, got {context_size}, {image_size}, {num_samples}, "
                             f"{policy_batch_size}")
        self.policy, self.context_size, self.image_size = policy, context_size, image_size
        self.num_samples, self.policy_batch_size = num_samples, policy_batch_size
        self.restart_after_turn = restart_after_turn
        self.device = torch.device(device) if device is not None else None
        self.inputs = PolicyInputs(getattr(policy, "inputs_cfg", InputConfig()), image_size)
        self.memory = RouteMemory(self.inputs, bump_radius, bump_weight, sensor, **(memory or {}))
        self.frames_between = self.memory.frames_between
        self.look_first_view = look_first_view  # degrees of view: turn to look before moving out of it (None: off)
        self.sample_choice, self.clear_margin = sample_choice, float(clear_margin)
        if bump_veto and not self.memory.active:
            raise ValueError("evaluation.bump_veto falls back on the route cue: the policy has none "
                             "(model.inputs.condition=relative, route_points > 0)")
        self.bump_veto = bool(bump_veto)
        self._tokens: dict[int, deque] = {}  # episode -> (d_model,) tokens of its last context_size + 1 frames
        self._plan_tokens: dict[str, torch.Tensor] = {}  # scene -> (d_model,) floor-plan token

    def _device(self) -> torch.device:
        if self.device is not None:
            return self.device
        params = next(iter(self.policy.parameters()), None) if hasattr(self.policy, "parameters") else None
        return params.device if params is not None else torch.device("cpu")

    def _batched(self, encode, *arrays: np.ndarray) -> torch.Tensor:
        """``encode`` over the rows of ``arrays`` ((N, ...) float32 each) in calls of exactly
        ``policy_batch_size`` rows, the last padded with copies of the last row -> (N, ...) on the device."""
        n, k, device = len(arrays[0]), self.policy_batch_size, self._device()
        padded = [torch.from_numpy(np.concatenate([a, np.repeat(a[-1:], -n % k, axis=0)])).to(device) for a in arrays]
        return torch.cat([encode(*(x[i:i + k] for x in padded)) for i in range(0, len(padded[0]), k)])[:n]

    def _frame_tokens(self, observations: list[Observation]) -> tuple[torch.Tensor, np.ndarray]:
        """Encodes the observations' new frames and keeps their tokens; returns (n, C+1, d_model) obs_tokens
        and the (n, 3, S, S) prepared current frames."""
        frames, owners, current = [], [], []
        for obs in observations:
            if obs.image is None:
                raise ValueError(f"FloDiffAgent needs the current frame, observation {obs.key} has none")
            restart = obs.new_episode or obs.key not in self._tokens or (obs.turned and self.restart_after_turn)
            if restart:
                self._tokens[obs.key] = deque(maxlen=self.context_size + 1)
            recent = [] if restart and not obs.new_episode else obs.recent_frames
            for image in [*recent, obs.image][-(self.context_size + 1):]:
                frames.append(self.inputs.frame(image))
                owners.append(obs.key)
            current.append(len(frames) - 1)
        for key, token in zip(owners, self._batched(self.policy.encode_frames, np.stack(frames))):
            self._tokens[key].append(token)
        rows = []
        for obs in observations:
            kept = list(self._tokens[obs.key])
            rows.append(torch.stack([kept[0]] * (self.context_size + 1 - len(kept)) + kept))
        return torch.stack(rows), np.stack([frames[i] for i in current])

    def _scene_plan_token(self, scene: str, floor_plan: np.ndarray) -> torch.Tensor:
        if scene not in self._plan_tokens:
            plan = torch.from_numpy(self.inputs.floor_plan(scene, floor_plan))[None].to(self._device())
            self._plan_tokens[scene] = self.policy.encode_floor_plan(plan)[0]
        return self._plan_tokens[scene]

    def batch(self, observations: list[Observation]) -> dict[str, torch.Tensor]:
        """The policy's inputs for ``observations``: ``obs_tokens`` (n, C+1, d_model) and, unless the policy
        masks the floor plan, ``plan_token`` (n, d_model) and, with a depth sensor, ``camera_depths`` (n, K)
        on the policy's device; the other keys of
        ``flona.data.inputs`` but the images on the CPU. Encodes the new frames (and keeps their tokens)."""
        obs_tokens, current = self._frame_tokens(observations)
        rows = [self.inputs.without_frames(o.scene, o.floor_plan, o.map_frame, o.position, o.yaw, o.goal,
                                           route_grid=grid)
                for o, grid in zip(observations, self.memory.route_grids(observations))]
        out = {key: torch.from_numpy(np.stack([r[key] for r in rows])) for key in rows[0] if key != "floor_plan"}
        out["obs_tokens"] = obs_tokens
        source = self.policy.plan_token_source
        if source == "plan":
            out["plan_token"] = torch.stack([self._scene_plan_token(o.scene, o.floor_plan) for o in observations])
        elif source == "rgb_and_plan":
            plans = np.stack([r["floor_plan"] for r in rows])
            out["plan_token"] = self._batched(self.policy.encode_floor_plan, plans, current)
        if getattr(self.policy, "sensor_columns", 0):  # the depth sensor reads the current frames, as in training
            out["camera_depths"] = self._batched(self.policy.camera_depths, current)
        return out

    def plan(self, observations: list[Observation]) -> list[np.ndarray]:
        from flona.policies.priors import rotate

        if not observations:
            return []
        device, n, k = self._device(), len(observations), self.policy_batch_size
        pad = -n % k  # rows repeating the last observation, so that every call has k rows
        seeds = [o.seed for o in observations] + [observations[-1].seed] * pad
        chunks = []
        with evaluation_mode(self.policy, inference=False):
            inputs = {key: torch.cat([v, v[-1:].expand(pad, *v.shape[1:])])
                      for key, v in self.batch(observations).items()}
            for start in range(0, n + pad, k):
                batch = {key: v[start:start + k].to(device) for key, v in inputs.items()}
                generators = [torch.Generator().manual_seed(s) for s in seeds[start:start + k]]
                if self.sample_choice == "clear" or self.bump_veto:
                    local = self._chosen(self.policy.predict_action_chunk(
                        batch, num_samples=self.num_samples, generator=generators, frame="robot", average=False),
                        observations[start:start + k], batch)
                else:
                    local = self.policy.predict_action_chunk(batch, num_samples=self.num_samples,
                                                             generator=generators, frame="robot")
                # placed at the pose the agent was given, so that the rollout executes exactly the
                # robot-frame motion (for Naive-FloDiff, whose own pose estimate differs, too)
                chunks.append(rotate(local, batch["yaw"]) + batch["position"][:, None])
        chunk = torch.cat(chunks)
        if chunk.ndim != 3 or chunk.shape[0] != n + pad or chunk.shape[2] != 2:
            raise ValueError(f"predict_action_chunk returned shape {tuple(chunks[0].shape)}, expected ({k}, H_p, 2)")
        plans = list(chunk[:n].detach().to("cpu", torch.float64).numpy())
        if self.look_first_view:
            half = np.radians(self.look_first_view) / 2
            plans = [look_first(p, o.position, o.yaw, half) for p, o in zip(plans, observations)]
        return plans

    def _chosen(self, samples: torch.Tensor, observations: list[Observation], batch: dict) -> torch.Tensor:
        """(k, S, H, 2) robot-frame samples -> (k, H, 2): per row the mean of the samples kept by ``bump_veto``
        and, with ``sample_choice=clear``, of those among them with the fewest waypoints past the current frame's
        free space; the route cue where the veto keeps none (padding rows and unread frames: all samples)."""
        fallback = self.policy.route_chunk(batch) if self.bump_veto else None
        rows = []
        for i in range(len(samples)):
            keep = torch.ones(samples.shape[1], dtype=torch.bool)
            obs = observations[i] if i < len(observations) else None
            if obs is not None and self.bump_veto:
                keep = self._clear_of_bumps(samples[i].detach().cpu(), obs)
                if not keep.any():
                    rows.append(fallback[i].to(samples))
                    continue
            reading = self.memory.reading(obs.key) if obs is not None and self.sample_choice == "clear" else None
            if reading is not None:
                beyond = torch.from_numpy(waypoints_beyond_view(samples[i].detach().cpu().numpy(),
                                                                self.memory.sensor.angles, reading, self.clear_margin))
                keep = keep & (beyond == beyond[keep].min())
            rows.append(samples[i, keep.to(samples.device)].mean(0))
        return torch.stack(rows)

    def _clear_of_bumps(self, samples: torch.Tensor, obs: Observation) -> torch.Tensor:
        """(S,) whether each of (S, H, 2) robot-frame samples keeps all its waypoints over ``bump_radius`` from
        the bumps of ``obs``'s episode."""
        from flona.policies.priors import rotate

        bumps = self.memory.bumps(obs.key)
        if not bumps:
            return torch.ones(samples.shape[0], dtype=torch.bool)
        offsets = torch.from_numpy(np.stack(bumps) - obs.position)[None]  # (1, K, 2) world metres from the robot
        local = rotate(offsets, torch.tensor([-obs.yaw], dtype=torch.float64))[0]
        gaps = torch.cdist(samples.double().reshape(-1, 2), local).view(*samples.shape[:2], -1)  # (S, H, K)
        return (gaps > self.memory.radius).all(-1).all(-1)

    def forget(self, key: int) -> None:
        self._tokens.pop(key, None)
        self.memory.forget(key)
