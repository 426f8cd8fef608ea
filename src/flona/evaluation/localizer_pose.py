"""The localizer as a rollout pose source: ``pose.name=localizer`` (``conf/pose/localizer.yaml``).

``flona.evaluation.pose_sources.make_pose_source`` imports it when a config asks for it.

Per estimate the network predicts the current frame's column depths; ``mode="single"`` matches them
alone against the scene's ray table, ``mode="fused"`` together with the frames of the episode's last
``fuse_frames - 1`` estimates at their odometry (``TableMatcher.localize_fused``), ``mode="filter"`` runs a
histogram filter over the episode: reset at each episode (uniform, or a Gaussian around the start pose with
``init="start"``), moved between two estimates by the odometry = the relative motion of the two TRUE poses (plus optional Gaussian noise),
then updated by the frame. With ``frames_between`` > 0 the filter also steps through that many frames of
the waypoints passed since the last estimate (the rollout renders them for it), each at its odometry: more
views per plan, as a robot whose camera keeps running between plans has. Estimates lie on the table's grid
(0.1 m, 10 degrees by default).

Scenes: the floor plan, map frame and camera fov of ``episode.scene`` come from the dataset at ``root``
(the one the episodes are drawn from), or from ``scenes`` {name: (floor_plan, frame)} (objects with
``floor_plan`` and ``frame`` attributes, such as the rollout's ``SceneAssets``, work too).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from flona.data.transforms import prepare_image
from flona.evaluation.episode import EpisodeSpec, episode_seed
from flona.localization.checkpoint import TrainedLocalizer, load_localizer
from flona.localization.filter import HistogramFilter, TableMatcher, apply_motion, relative_motion
from flona.map_frame import MapFrame

MODES = ("filter", "single", "fused")
INITS = ("uniform", "start")


def _pair(value: Sequence[float], name: str, positive: bool) -> tuple[float, float]:
    pair = tuple(float(v) for v in value)
    bad = len(pair) != 2 or not np.isfinite(pair).all() or any(v <= 0 if positive else v < 0 for v in pair)
    if bad:
        raise ValueError(f"pose.{name} must be two {'positive' if positive else 'non-negative'} numbers "
                         f"[metres, radians], got {value}")
    return pair


class LocalizerPose:
    """Pose estimates of a trained F3Loc-style localizer from the rendered frames.

    ``checkpoint``: a localizer checkpoint path (or a ``TrainedLocalizer`` already loaded); ``mode``:
    filter | single; ``init``: uniform | start (filter mode), ``init_std`` [metres, radians] of the start
    Gaussian; ``motion_std`` [metres, radians]: the filter's motion noise (F3Loc: 0.1, 0.1);
    ``odometry_noise`` [metres on dx and dy, radians]: Gaussian noise on the true odometry, drawn from
    (``seed``, episode); ``image_size``: network input side (None: the checkpoint's training size);
    ``fov`` degrees (None: the scene's camera fov, else the checkpoint's); ``temperature``: lambda of the
    likelihood exp(-L1 / lambda), metres (None: the checkpoint's; it only matters to the filter);
    ``frames_between``: frames of the passed waypoints the filter also steps through before each estimate
    (filter mode); ``table_cache_dir``: where ray tables are cached (None: built in memory); ``device``: where
    the network runs.
    """

    uses_images = True

    def __init__(self, checkpoint: str | Path | TrainedLocalizer | None = None, mode: str = "filter",
                 init: str = "uniform", init_std: Sequence[float] = (0.5, 0.5),
                 motion_std: Sequence[float] = (0.1, 0.1), odometry_noise: Sequence[float] = (0.0, 0.0),
                 image_size: int | None = None, fov: float | None = None, temperature: float | None = None,
                 frames_between: int = 0, fuse_frames: int = 6, table_cache_dir: str | Path | None = None,
                 device: str = "cpu", root: str | Path | None = None,
                 scenes: Mapping[str, Any] | None = None, seed: int = 0):
        if mode not in MODES:
            raise ValueError(f"pose.mode must be one of {MODES}, got {mode!r}")
        if init not in INITS:
            raise ValueError(f"pose.init must be one of {INITS}, got {init!r}")
        if root is None and scenes is None:
            raise ValueError("the localizer pose source needs the scenes' floor plans: set pose.root "
                             "(the dataset root, default ${data.root}) or pass scenes={name: (floor_plan, frame)}")
        if fov is not None and not 0 < float(fov) < 180:
            raise ValueError(f"pose.fov must lie in (0, 180) degrees, got {fov}")
        if int(frames_between) < 0 or (int(frames_between) > 0 and mode != "filter"):
            raise ValueError(f"pose.frames_between must be >= 0, and 0 unless pose.mode=filter; got "
                             f"{frames_between} with mode {mode!r}")
        self.mode, self.init, self.seed = mode, init, int(seed)
        self.frames_between = int(frames_between)
        if int(fuse_frames) < 1:
            raise ValueError(f"pose.fuse_frames must be >= 1, got {fuse_frames}")
        self.fuse_frames = int(fuse_frames)
        self.init_std = _pair(init_std, "init_std", positive=True)
        self.motion_std = _pair(motion_std, "motion_std", positive=True)
        self.odometry_noise = _pair(odometry_noise, "odometry_noise", positive=False)
        self.localizer = checkpoint if isinstance(checkpoint, TrainedLocalizer) else \
            load_localizer(checkpoint, device, key="pose.checkpoint")
        self.localizer.model.to(device).eval()
        self.image_size = int(image_size) if image_size is not None else self.localizer.image_size
        if self.image_size is None or self.image_size < 1:
            raise ValueError("pose.image_size must be set: the checkpoint does not record its training image size")
        if temperature is not None and not float(temperature) > 0:
            raise ValueError(f"pose.temperature must be positive, got {temperature}")
        self.fov = None if fov is None else float(fov)
        self.temperature = None if temperature is None else float(temperature)
        self.table_cache_dir = table_cache_dir
        self._reader = None
        if root is not None:
            from flona.data.reader import FloNaDataset

            self._reader = FloNaDataset(root)
        self._scenes = dict(scenes or {})
        self._matchers: dict[str, TableMatcher] = {}  # per scene; shared by the forks (read-only)
        self._clear()

    def _clear(self) -> None:
        self._matcher: TableMatcher | None = None
        self._filter: HistogramFilter | None = None
        self._previous: np.ndarray | None = None
        self._kept: list[tuple[np.ndarray, np.ndarray]] = []  # fused: (dead-reckoned pose, depths) per estimate
        self._rng: np.random.Generator | None = None

    def fork(self) -> "LocalizerPose":
        """An independent instance (own filter and noise) sharing the network, the scenes and their tables."""
        twin = copy.copy(self)
        twin._clear()
        return twin

    def _scene_maps(self, name: str) -> tuple[np.ndarray, MapFrame, float | None]:
        """(floor plan, map frame, camera fov in degrees or None) of scene ``name``."""
        if name in self._scenes:
            entry = self._scenes[name]
            if hasattr(entry, "floor_plan") and hasattr(entry, "frame"):
                return entry.floor_plan, entry.frame, None
            floor_plan, frame = entry
            return floor_plan, frame, None
        if self._reader is None:
            raise ValueError(f"scene {name!r} is not among the localizer's scenes {sorted(self._scenes)}")
        meta = self._reader.scene_meta(name) or {}
        fov = meta.get("camera", {}).get("fov")
        return self._reader.floor_plan(name), self._reader.map_frame(name), None if fov is None else float(fov)

    def matcher(self, name: str) -> TableMatcher:
        """The matcher of scene ``name`` (its ray table built or read from the cache once)."""
        if name not in self._matchers:
            floor_plan, frame, scene_fov = self._scene_maps(name)
            table = self.localizer.table.table(floor_plan, frame, self.table_cache_dir, name)
            fov = self.fov if self.fov is not None else scene_fov
            self._matchers[name] = self.localizer.model.matcher(table, fov, self.temperature)
        return self._matchers[name]

    def reset(self, episode: EpisodeSpec) -> None:
        self._clear()
        self._matcher = self.matcher(episode.scene)
        self._rng = np.random.default_rng(episode_seed(self.seed, episode, "odometry"))
        if self.mode == "filter":
            self._filter = HistogramFilter(self._matcher, *self.motion_std)
            if self.init == "start":
                self._filter.reset_around(episode.start, *self.init_std)

    def _odometry(self, previous: np.ndarray, current: np.ndarray) -> np.ndarray:
        odometry = relative_motion(previous, current)
        sigma_xy, sigma_theta = self.odometry_noise
        if sigma_xy > 0 or sigma_theta > 0:
            odometry = odometry + self._rng.normal(0.0, [sigma_xy, sigma_xy, sigma_theta])
        return odometry

    def estimate(self, true_x: float, true_y: float, true_yaw: float, image: np.ndarray | None,
                 between=()) -> tuple[float, float, float]:
        """(x, y) metres and yaw radians from ``image`` (R, R, 3) uint8, the frame at the true pose (and, in
        filter mode, the (true pose, frame) pairs ``between``, oldest first); true poses serve the odometry only."""
        if self._matcher is None:
            raise RuntimeError("LocalizerPose.estimate before reset(episode)")
        if image is None:
            raise ValueError("the localizer pose source needs the current frame (got image=None)")
        # the rollout renders as many frames between plans as its most demanding reader asks for: take ours
        earlier = list(between)[-self.frames_between:] if self.frames_between else []
        views = [*earlier, ((true_x, true_y, true_yaw), image)]
        for _, frame in views:
            frame = np.asarray(frame)
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise ValueError(f"expected (R, R, 3) uint8 frames, got {frame.dtype} {frame.shape}")
        batch = torch.from_numpy(np.stack([prepare_image(np.asarray(f), self.image_size, square="crop")
                                           for _, f in views]))
        seen = self.localizer.model.observations_eval(batch)  # column depths or their bin distributions
        if self.mode == "single":
            pose = self._matcher.localize(seen[-1])
        elif self.mode == "fused":
            pose = self._fused(np.array([true_x, true_y, true_yaw], dtype=np.float64), seen[-1])
        else:
            for (true, _), d in zip(views, seen):
                true = np.asarray(true, dtype=np.float64)
                odometry = None if self._previous is None else self._odometry(self._previous, true)
                pose = self._filter.step(d, odometry)
                self._previous = true
        self._previous = np.array([true_x, true_y, true_yaw], dtype=np.float64)
        return float(pose[0]), float(pose[1]), float(pose[2])

    def _fused(self, true: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """Fused mode: the pose that best explains the observation ``seen`` and those kept of the last estimates,
        placed by dead reckoning on the (possibly noisy) odometry."""
        here = true if self._previous is None else apply_motion(self._kept[-1][0],
                                                                 self._odometry(self._previous, true))
        self._kept = [*self._kept, (here, seen)][-self.fuse_frames:]
        relative = np.stack([relative_motion(here, pose) for pose, _ in self._kept])
        return self._matcher.localize_fused(np.stack([d for _, d in self._kept]), relative)

