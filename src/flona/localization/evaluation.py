"""Offline evaluation of a trained localizer on the frames of a dataset's test scenes (F3Loc's protocol).

- Single-frame recall at 0.1 / 0.5 / 1 m and at 1 m & 30 degrees: ``frames_per_scene`` seeded frames per
  scene, each localized alone on its scene's ray table; the same recall for a pose drawn uniformly over the
  floor (the table's valid cells inside the outer walls, any orientation): the chance level.
- Fused recall: each of those frames matched together with up to ``fuse_frames`` - 1 earlier frames of its
  trajectory, ``fuse_spacing`` frames apart, at their known relative poses (the robot's odometry; see
  ``filter.TableMatcher.fused_cost``): what a robot that remembers its last few views gets from one match.
- The error budget: the same matching and filter fed the exact floor-plan depths of each frame's true pose
  (the oracle), with the likelihood temperature calibrated for exact depths on the single frames. The
  oracle is what a perfect depth network would reach with this camera, table and filter;
  the gap from the network to the oracle is the network's, the gap from the oracle to 100 % is matching's
  and filtering's (and the field of view's).
- Sequential success at 1 m per step: ``num_sequences`` windows of ``sequence_length`` steps
  (``sequence_stride`` frames apart), drawn uniformly among all such windows of the test trajectories, each
  filtered from a uniform belief with the odometry of the ground-truth poses (F3Loc reports the value
  after 100 steps). Steps are 2 frames (about 0.09 m) apart by default (``sequence_stride=1``: one frame).
  With F3Loc's fixed, soft likelihood (exp(-L1 / 40 m)) its motion noise (0.1 m, 0.1 rad per step)
  outweighs the evidence at single-frame steps: in a check with exact depths on the small world, 1 of 4
  sequences of 100 single-frame steps ended within 1 m. The localizer's calibrated temperature (kept in
  its checkpoint) sharpens the likelihood to what its depth error supports.

Outputs in ``out_dir``: ``localization_metrics.json``, ``localization.md`` (the table next to F3Loc's
published numbers, also printed), ``localization_sequential.png`` (success against the step) and
``localization_recall.png`` (recall against the distance threshold: network, oracle and random),
``localization_frames.csv`` (every frame's errors, for paired comparisons: ``flona.report compare``). The
dataset need not be the one the localizer was trained on (the camera-height study evaluates a 1.7 m
localizer on the 0.85 m test scenes).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flona.data.episodes import trajectory_yaws
from flona.data.reader import DatasetError, FloNaDataset
from flona.data.transforms import prepare_images
from flona.errors import CheckpointError
from flona.io import atomic_write_json, atomic_write_text
from flona.localization.checkpoint import TableSpec, TrainedLocalizer, depth_map_of, load_localizer
from flona.localization.depth import floorplan_depths
from flona.localization.filter import calibrated_temperature, relative_motion
from flona.localization.metrics import pose_errors, recall, recall_curve, sequential_success
from flona.localization.report import (PUBLISHED_F3LOC, SEQUENTIAL_THRESHOLD, markdown_table, plot_recall,
                                       plot_sequential)
from flona.planning.raycast import RayCaster
from flona.localization.table import RayTable, interior_mask

CURVE_THRESHOLDS = np.round(np.arange(0.05, 3.0001, 0.05), 2)  # metres, the recall figure's x axis


@dataclass(frozen=True)
class LocalizationEvalConfig:
    """The optional ``localization`` node of an evaluate config (keyword arguments of ``evaluate_localizer``)."""

    split: str = "test"
    frames_per_scene: int = 64
    sequence_length: int = 100
    num_sequences: int = 32
    sequence_stride: int = 2
    fuse_frames: int = 6
    fuse_spacing: int = 12
    motion_std: tuple[float, float] = (0.1, 0.1)
    temperature: float | None = None
    batch_size: int = 32
    device: str | None = None  # None: ``evaluation.device`` of the config when it has one, else cpu


@dataclass
class _Scene:
    name: str
    fov: float
    table: RayTable
    caster: RayCaster
    floor_cells: np.ndarray  # (M,) flat indices of valid table cells inside the outer walls


def predict_depths(loc: TrainedLocalizer, images: list[np.ndarray], size: int, batch_size: int,
                   quantile: float | None = None) -> np.ndarray:
    """(N, num_columns) float64 metres: the network's column depths of uint8 frames, in eval mode (the bins'
    expectation, or their ``quantile``)."""
    return torch.cat([loc.model.column_depths_eval(batch, quantile) for batch in _batches(images, size, batch_size)]
                     ).double().cpu().numpy()


def predict_observations(loc: TrainedLocalizer, images: list[np.ndarray], size: int,
                         batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The network's expected column depths (N, num_columns) float64 metres of uint8 frames and what its
    matcher reads of them (``F3LocLocalizer.observations``), from one pass in eval mode."""
    h = loc.model.hparams
    if h.matching == "l1":
        depths = predict_depths(loc, images, size, batch_size) if images else np.empty((0, h.num_columns))
        return depths, depths
    if not images:
        return np.empty((0, h.num_columns)), np.empty((0, h.num_columns, len(loc.model.bins)))
    probs = torch.cat([loc.model.column_bins_eval(batch) for batch in _batches(images, size, batch_size)])
    return loc.model.bins.mean_of(probs).double().cpu().numpy(), loc.model.observations(probs)


def _batches(images: list[np.ndarray], size: int, batch_size: int):
    for i in range(0, len(images), batch_size):
        yield prepare_images(images[i:i + batch_size], size, square="crop")


def _floor_cells(table: RayTable, floor_plan: np.ndarray, frame) -> np.ndarray:
    rows, cols = np.nonzero(table.valid)
    prow, pcol = frame.world_to_index(table.cell_xy(rows, cols))
    inside = interior_mask(floor_plan)[np.clip(prow, 0, frame.height - 1), np.clip(pcol, 0, frame.width - 1)]
    flat = np.ravel_multi_index((rows, cols), table.valid.shape)
    return flat[inside] if inside.any() else flat


def _scene(reader: FloNaDataset, name: str, loc: TrainedLocalizer, table_spec: TableSpec, cache_dir,
           fov: float | None) -> _Scene:
    meta = reader.scene_meta(name) or {}
    scene_fov = meta.get("camera", {}).get("fov", fov if fov is not None else loc.model.hparams.fov)
    floor_plan, frame = reader.floor_plan(name), reader.map_frame(name)
    table = table_spec.table(floor_plan, frame, cache_dir, name)
    h = loc.model.hparams
    reach = h.d_max / np.cos(np.radians(scene_fov) / 2) + 0.1
    return _Scene(name, float(scene_fov), table, RayCaster(floor_plan, frame, reach),
                  _floor_cells(table, floor_plan, frame))


def trajectory_poses(reader: FloNaDataset, name: str, k: int) -> np.ndarray:
    """(T, 3) [x, y, yaw] of trajectory ``k`` of scene ``name`` (metres, radians)."""
    traj = reader.trajectory(name, k)
    return np.column_stack([traj[:, :2], trajectory_yaws(traj)])


def sample_frames(reader: FloNaDataset, name: str, count: int, rng: np.random.Generator):
    """Up to ``count`` frames of scene ``name`` drawn uniformly without replacement: their (trajectory, frame)
    indices in order, each drawn trajectory's poses, and the frames' true poses (count, 3)."""
    index = [(k, i) for k in reader.trajectory_ids(name) for i in range(len(reader.trajectory(name, k)))]
    chosen = [index[j] for j in sorted(rng.choice(len(index), min(count, len(index)), replace=False))]
    poses = {k: trajectory_poses(reader, name, k) for k in {k for k, _ in chosen}}
    return chosen, poses, np.stack([poses[k][i] for k, i in chosen])


def _single_frames(reader, scenes, loc, size, frames_per_scene, batch_size, fuse, rng) -> dict:
    """Predicted, oracle (exact depths), random-floor and true poses (N, 3) and the depth L1 of seeded frames
    of every scene; with ``fuse`` (frames, spacing) also the poses of each frame fused with up to frames - 1
    earlier frames of its trajectory, ``spacing`` frames apart (network and exact depths)."""
    out = {key: [] for key in ("pred", "oracle", "chance", "gt", "l1", "fused", "fused_oracle")}
    nll, where = [], []
    h = loc.model.hparams
    for sc in scenes:
        chosen, poses, gt = sample_frames(reader, sc.name, frames_per_scene, rng)
        where += [(sc.name, k, i) for k, i in chosen]
        depths, seen = predict_observations(loc, [reader.frame(sc.name, k, i) for k, i in chosen], size, batch_size)
        labels = floorplan_depths(sc.caster, gt, h.num_columns, sc.fov, h.d_min, h.d_max)
        matcher = loc.model.matcher(sc.table, sc.fov)
        out["pred"].append(np.stack([matcher.localize(d) for d in seen]))
        out["oracle"].append(np.stack([matcher.localize(d) for d in labels]))
        nll += [v for v in (matcher.nll_per_temperature(d, p) for d, p in zip(labels, gt)) if v is not None]
        cells = np.unravel_index(rng.choice(sc.floor_cells, len(chosen)), sc.table.valid.shape)
        out["chance"].append(sc.table.pose_of(*cells, rng.integers(0, sc.table.n_orientations, len(chosen))))
        out["gt"].append(gt)
        out["l1"].append(np.abs(depths - labels).mean(axis=1))
        if fuse is not None:
            count, spacing = fuse
            for (k, i), current, own in zip(chosen, gt, seen):
                steps = [t for t in range(i - spacing, i - count * spacing, -spacing) if t >= 0]  # earlier frames
                relative = np.stack([relative_motion(current, poses[k][t]) for t in [i, *steps]])
                _, earlier = predict_observations(loc, [reader.frame(sc.name, k, t) for t in steps], size, batch_size)
                exact = floorplan_depths(sc.caster, poses[k][[i, *steps]], h.num_columns, sc.fov, h.d_min, h.d_max)
                out["fused"].append(matcher.localize_fused(np.concatenate([own[None], earlier]), relative)[None])
                out["fused_oracle"].append(matcher.localize_fused(exact, relative)[None])
    result = {key: np.concatenate(value) for key, value in out.items() if value}
    return {**result, "depth_l1": float(result["l1"].mean()),
            "oracle_temperature": calibrated_temperature(np.stack(nll)), "where": where}


def frames_csv(frames: dict) -> str:
    """One row per evaluated frame (scene, trajectory, frame index, true pose, each estimate's position error in
    metres and yaw error in degrees, the mean column-depth error in metres): what paired comparisons of two
    localizers on the same frames read."""
    columns = ["scene", "trajectory", "frame", "x", "y", "yaw", "depth_l1_m"]
    values = [frames["gt"][:, 0], frames["gt"][:, 1], frames["gt"][:, 2], frames["l1"]]
    for key in ("pred", "oracle", "fused", "fused_oracle"):
        if key in frames:
            dist, dyaw = pose_errors(frames[key], frames["gt"])
            columns += [f"{key}_error_m", f"{key}_yaw_error_deg"]
            values += [dist, dyaw]
    rows = [",".join(columns)]
    for j, (name, k, i) in enumerate(frames["where"]):
        rows.append(",".join([name, str(k), str(i), *(f"{float(v[j]):.4f}" for v in values)]))
    return "\n".join(rows) + "\n"


def _sequences(reader, scenes, loc, size, length, count, stride, batch_size, temperature, oracle_temperature,
               motion_std, rng) -> tuple[np.ndarray, np.ndarray]:
    """(S, length) position errors (metres) of filtered windows drawn uniformly (without replacement) among
    all windows of the scenes' trajectories: fed the network's depths (likelihood ``temperature``), and fed
    the exact ones (``oracle_temperature``)."""
    span = (length - 1) * stride + 1
    lengths = [(sc, k, len(reader.trajectory(sc.name, k))) for sc in scenes for k in reader.trajectory_ids(sc.name)]
    windows = np.array([max(n - span + 1, 0) for _, _, n in lengths])
    if windows.sum() == 0:
        raise ValueError(f"no trajectory has the {span} frames a sequence of {length} steps {stride} frames "
                         f"apart needs (the longest has {max(n for _, _, n in lengths)}): lower sequence_length "
                         f"or sequence_stride")
    bounds = np.cumsum(windows)
    errors, oracle_errors = [], []
    h = loc.model.hparams
    for w in np.sort(rng.choice(bounds[-1], min(count, int(bounds[-1])), replace=False)):
        j = int(np.searchsorted(bounds, w, side="right"))
        sc, k, _ = lengths[j]
        start = int(w - (bounds[j] - windows[j]))
        poses = trajectory_poses(reader, sc.name, k)
        steps = np.arange(start, start + span, stride)
        _, observed = predict_observations(loc, [reader.frame(sc.name, k, int(i)) for i in steps], size, batch_size)
        exact = floorplan_depths(sc.caster, poses[steps], h.num_columns, sc.fov, h.d_min, h.d_max)
        for seen, out, lam in ((observed, errors, temperature), (exact, oracle_errors, oracle_temperature)):
            filt = loc.model.histogram_filter(sc.table, sc.fov, *motion_std, temperature=lam)
            errs = []
            for t, i in enumerate(steps):
                odometry = relative_motion(poses[steps[t - 1]], poses[i]) if t else None
                est = filt.step(seen[t], odometry)
                errs.append(float(np.hypot(*(est[:2] - poses[i, :2]))))
            out.append(errs)
    return np.asarray(errors), np.asarray(oracle_errors)


def evaluate_localizer(ckpt_path: str | Path | TrainedLocalizer, root: str | Path, out_dir: str | Path,
                       split: str = "test",
                       frames_per_scene: int = 64, sequence_length: int = 100, num_sequences: int = 32,
                       sequence_stride: int = 2, fuse_frames: int = 6, fuse_spacing: int = 12,
                       motion_std: tuple[float, float] = (0.1, 0.1),
                       fov: float | None = None, image_size: int | None = None,
                       cache_dir: str | Path | None = None, table: TableSpec | None = None,
                       temperature: float | None = None, batch_size: int = 32, device: str = "cpu",
                       seed: int = 0, checkpoint: str = "(in memory)") -> dict:
    """Evaluate the localizer checkpoint ``ckpt_path`` (or a ``TrainedLocalizer`` already loaded) on the
    ``split`` scenes of the dataset at ``root``; writes the outputs (module docstring) to ``out_dir`` and
    returns the metrics dict.

    ``fuse_frames`` (1: off) and ``fuse_spacing``: the fused recall's frames and their spacing in frames;
    ``motion_std`` [metres, radians]: the filter's motion noise per step (F3Loc's: 0.1, 0.1);
    ``fov`` degrees: for scenes without camera metadata (default: the checkpoint's); ``image_size``: network
    input side (default: the checkpoint's training size); ``cache_dir``: ray-table cache; ``table``: table
    settings (default: the checkpoint's training data's); ``temperature``: the filter's likelihood lambda
    (metres, default the checkpoint's; single-frame argmax poses do not depend on it); ``seed`` fixes the
    frames, the random poses and the sequences; ``checkpoint``: the name the outputs give a loaded localizer.
    """
    for name, value in (("frames_per_scene", frames_per_scene), ("sequence_length", sequence_length),
                        ("num_sequences", num_sequences), ("sequence_stride", sequence_stride),
                        ("fuse_frames", fuse_frames), ("fuse_spacing", fuse_spacing), ("batch_size", batch_size)):
        if int(value) < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")
    if temperature is not None and not float(temperature) > 0:
        raise ValueError(f"temperature must be positive, got {temperature}")
    if len(motion_std) != 2 or not all(float(v) > 0 for v in motion_std):
        raise ValueError(f"motion_std must be two positive numbers [metres, radians], got {motion_std}")
    if isinstance(ckpt_path, TrainedLocalizer):
        loc, ckpt_path = ckpt_path, checkpoint
        loc.model.to(device).eval()
    else:
        loc = load_localizer(ckpt_path, device, key="ckpt_path")
    size = int(image_size) if image_size is not None else loc.image_size
    if size is None:
        raise ValueError("image_size must be given: the checkpoint does not record its training image size")
    if loc.image_size is not None and size != loc.image_size:
        warnings.warn(f"evaluating at image_size {size}, the localizer was trained at {loc.image_size}")
    reader = FloNaDataset(root)
    entries = reader.scenes(split)
    if not entries:
        raise DatasetError(f"no {split} scenes in {root}")
    table_spec = table or loc.table
    lam = float(loc.model.hparams.temperature if temperature is None else temperature)
    scenes = [_scene(reader, e.name, loc, table_spec, cache_dir, fov) for e in entries]
    rngs = [np.random.default_rng([int(seed), stream]) for stream in range(2)]
    fuse = (int(fuse_frames), int(fuse_spacing)) if int(fuse_frames) > 1 else None
    frames = _single_frames(reader, scenes, loc, size, int(frames_per_scene), int(batch_size), fuse, rngs[0])
    errors, oracle_errors = _sequences(reader, scenes, loc, size, int(sequence_length), int(num_sequences),
                                       int(sequence_stride), int(batch_size), lam, frames["oracle_temperature"],
                                       tuple(float(v) for v in motion_std), rngs[1])
    success = sequential_success(errors, SEQUENTIAL_THRESHOLD)
    oracle_success = sequential_success(oracle_errors, SEQUENTIAL_THRESHOLD)
    dist, _ = pose_errors(frames["pred"], frames["gt"])
    metrics = {
        "checkpoint": str(ckpt_path), "root": str(root), "split": split, "scenes": [s.name for s in scenes],
        "image_size": size, "frames": int(len(frames["gt"])), "frames_per_scene": int(frames_per_scene),
        "seed": int(seed), "temperature": lam,
        "table": {"cell": table_spec.cell, "orientations": table_spec.orientations,
                  "max_range": table_spec.max_range, "interior_only": table_spec.interior_only},
        "depth_l1_m": frames["depth_l1"], "median_position_error_m": float(np.median(dist)),
        "single_frame": recall(frames["pred"], frames["gt"]),
        "random_floor": recall(frames["chance"], frames["gt"]),
        "fused": None if fuse is None else {"frames": fuse[0], "spacing": fuse[1],
                                            "single_frame": recall(frames["fused"], frames["gt"]),
                                            "oracle": recall(frames["fused_oracle"], frames["gt"])},
        "sequential": {"threshold_m": SEQUENTIAL_THRESHOLD, "sequences": int(len(errors)),
                       "motion_std": [float(v) for v in motion_std],
                       "steps": int(sequence_length), "stride": int(sequence_stride),
                       "success": [float(v) for v in success], "final": float(success[-1])},
        "oracle": {"single_frame": recall(frames["oracle"], frames["gt"]), "temperature": frames["oracle_temperature"],
                   "median_position_error_m": float(np.median(pose_errors(frames["oracle"], frames["gt"])[0])),
                   "sequential": {"success": [float(v) for v in oracle_success],
                                  "final": float(oracle_success[-1])}},
        "recall_curve": {"thresholds_m": CURVE_THRESHOLDS.tolist(),
                         **{name: recall_curve(frames[key], frames["gt"], CURVE_THRESHOLDS).tolist()
                            for name, key in (("network", "pred"), ("oracle", "oracle"), ("random", "chance"))}},
        "published_f3loc": dict(PUBLISHED_F3LOC),
    }
    out_dir = Path(out_dir)
    table_md = markdown_table(metrics)
    atomic_write_json(out_dir / "localization_metrics.json", metrics)
    atomic_write_text(out_dir / "localization.md", table_md)
    atomic_write_text(out_dir / "localization_frames.csv", frames_csv(frames))
    plot_sequential(success, out_dir / "localization_sequential.png", oracle_success)
    plot_recall(metrics["recall_curve"], out_dir / "localization_recall.png")
    print(table_md)
    return metrics


def obstacle_sensor_of(path, fov: float, device: str, quantile: float | None = None):
    """The obstacle sensor the checkpoint at ``path`` (``ckpt_path``) holds, reading frames as in rollouts:
    a localizer trained on traversability depths (``NetworkObstacles``, with ``quantile``: see
    ``evaluation.obstacles.quantile``) or a FloDiff policy's obstacle head (``PolicyObstacles`` over ``fov``
    degrees); None for a localizer of the floor plan."""
    from flona.checkpoints import kind_of, read_checkpoint
    from flona.evaluation.route_memory import NetworkObstacles, PolicyObstacles

    ckpt = read_checkpoint(path, ("localizer", "flodiff"), "ckpt_path")
    if kind_of(ckpt) == "flodiff":
        heads = ckpt["hyper_parameters"].get("heads") or {}
        if not (heads.get("obstacle_columns") if isinstance(heads, Mapping) else getattr(heads, "obstacle_columns", 0)):
            raise CheckpointError(f"ckpt_path: {path} holds a FloDiff policy, expected an F3Loc-style localizer (or, "
                                  "to score it as an obstacle sensor, a FloDiff policy with an obstacle head: "
                                  "python -m flona.train +experiment=loc_gt model.heads.obstacle_columns=40)")
        from flona.policies import FloDiffPolicy

        return PolicyObstacles(FloDiffPolicy.load_from_checkpoint(path, map_location=device).eval(), fov)
    if depth_map_of(ckpt) != "traversability":
        return None
    return NetworkObstacles(path, device, key="ckpt_path", quantile=quantile)


def evaluate_localizer_from_config(cfg: Any, run_dir: str | Path) -> dict:
    """``evaluate_localizer`` from a composed config: ``cfg.ckpt_path``, the dataset and table settings of
    ``cfg.data`` (root, image_size, fov, table_cache_dir, table_*), ``cfg.seed``, and the optional
    ``cfg.localization`` node (``LocalizationEvalConfig``'s keys); writes to ``run_dir``."""
    from omegaconf import OmegaConf

    from flona.config import to_dataclass

    opts = to_dataclass(LocalizationEvalConfig, cfg.get("localization"), "localization")
    data = OmegaConf.to_container(cfg.data, resolve=True)
    device = opts.device or (cfg.get("evaluation") or {}).get("device", "cpu")
    path = cfg.get("ckpt_path")
    obstacles = (cfg.get("evaluation") or {}).get("obstacles") or {}
    sensor = obstacle_sensor_of(path, float(data["fov"]), device, obstacles.get("quantile"))
    if sensor is not None:  # no floor-plan matching: scored as an obstacle sensor
        from flona.localization.obstacle_evaluation import evaluate_obstacle_sensor

        return evaluate_obstacle_sensor(sensor, data["root"], run_dir, split=opts.split,
                                        plan_margin=obstacles.get("plan_margin"),
                                        frames_per_scene=opts.frames_per_scene, batch_size=opts.batch_size,
                                        seed=int(cfg.get("seed", 0)), checkpoint=str(path))
    loc = load_localizer(path, device, key="ckpt_path")
    return evaluate_localizer(loc, data["root"], run_dir, split=opts.split, checkpoint=str(cfg.get("ckpt_path")),
                              frames_per_scene=opts.frames_per_scene, sequence_length=opts.sequence_length,
                              num_sequences=opts.num_sequences, sequence_stride=opts.sequence_stride,
                              fuse_frames=opts.fuse_frames, fuse_spacing=opts.fuse_spacing,
                              motion_std=opts.motion_std,
                              fov=data.get("fov"), image_size=data.get("image_size"),
                              cache_dir=data.get("table_cache_dir"), table=TableSpec.from_data_hparams(data),
                              temperature=opts.temperature, batch_size=opts.batch_size, device=device,
                              seed=int(cfg.get("seed", 0)))
