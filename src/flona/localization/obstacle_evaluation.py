"""Offline evaluation of an obstacle sensor that reads the camera frame (a column-depth network trained on
traversability depths, ``+experiment=obstacle_depth``, or a FloDiff policy's obstacle head,
``model.heads.obstacle_columns``) on the frames of a dataset's scenes, by the rule the route memory applies;
the sensor reads the frames as it does in rollouts (``read_frames`` of ``NetworkObstacles`` / ``PolicyObstacles``).

A column gives a **sighting** when its distance along the ray is below ``seen_range`` and more than
``plan_margin`` short of the floor plan's own wall along that ray (``flona.data.inputs``). The truth is the
same rule applied to the ray cast on the traversability map (furniture included) from the frame's pose. Per
column, over ``frames_per_scene`` seeded frames per scene:

- **recall**: the share of true sightings (furniture within range) the network also reports, overall, within
  1 / 2 / 3 m and **placed** within 0.25 / 0.5 m of the true distance (a sighting placed too far marks route
  cells behind the furniture);
- **false sightings**: the share of columns that look at a floor-plan wall within range (nothing the plan
  leaves out) on which the network reports one, and the share over all columns without a true sighting;
- **read too near**: the share of columns with anything (a wall or furniture) within range that the network
  reads more than 0.15 m nearer than it is: on the seen map such readings close passages that are open (with a
  perfect depth camera read 0.15 m too near the route follower loses 21 points; readings 0.3 m too far cost
  nothing, docs/evaluation.md);
- the signed placement error (network minus truth, metres along the ray) of true sightings also reported:
  median and quartiles; the mean depth error along the rays, both capped at ``seen_range`` + ``plan_margin``
  (further, a reading changes no sighting), over all columns and over columns with something within range;
- **recall by kind** of what each true sighting's ray meets first (chair, table, box, ...: the furniture
  part's name without its number; generated scenes only, which name their parts in ``scene.json``): whether
  some kind (a table's top, seen almost edge-on from the camera's height) is missed more than the others.

Outputs in ``out_dir``: ``obstacle_sensor_metrics.json`` and ``obstacle_sensor.md`` (also printed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flona.data.inputs import InputConfig, sighting_mask
from flona.data.reader import DatasetError, FloNaDataset
from flona.io import atomic_write_json, atomic_write_text
from flona.localization.evaluation import sample_frames
from flona.planning.raycast import RayCaster
from flona.scenes import Scene

RANGE_BANDS = (1.0, 2.0, 3.0)  # metres: recall of true sightings nearer than each
PLACEMENT_TOLERANCES = (0.25, 0.5)  # metres along the ray
TOO_NEAR = 0.15  # metres along the ray: a reading this much short of the truth is "too near"


def sensor_scores(pred: np.ndarray, truth: np.ndarray, walls: np.ndarray, seen_range: float,
                  plan_margin: float, kinds: np.ndarray | None = None) -> dict:
    """Per-column scores (module doc) of (P, N) predicted and true obstacle distances and floor-plan wall
    distances, metres along the rays; ``kinds`` (P, N): what each true ray meets first (``furniture_kinds``),
    for the recall by kind. Shares in %; None where a share has no columns."""
    if not pred.shape == truth.shape == walls.shape:
        raise ValueError(f"predicted {pred.shape}, true {truth.shape} and wall {walls.shape} distances differ")
    said = sighting_mask(pred, walls, seen_range, plan_margin)
    real = sighting_mask(truth, walls, seen_range, plan_margin)
    plan_wall = ~real & (walls < seen_range)

    def share(hit: np.ndarray, of: np.ndarray) -> float | None:
        return float(100 * hit[of].mean()) if of.any() else None

    error = (pred - truth)[real & said]
    quartiles = np.percentile(error, [25, 50, 75]).tolist() if error.size else [None] * 3
    by_kind = {}
    for kind in sorted(set(kinds[real].tolist())) if kinds is not None else ():
        of = real & (kinds == kind)
        by_kind[kind] = {"sightings": int(of.sum()), "recall": share(said, of)}
    return {
        "columns": int(pred.size), "true_sightings": int(real.sum()), "plan_wall_columns": int(plan_wall.sum()),
        "recall": share(said, real),
        "recall_within_m": {f"{band:g}": share(said, real & (truth < band)) for band in RANGE_BANDS},
        "recall_placed_within_m": {f"{tol:g}": share(said & (np.abs(pred - truth) < tol), real)
                                   for tol in PLACEMENT_TOLERANCES},
        "false_on_plan_walls": share(said, plan_wall),
        "false_on_all": share(said, ~real),
        "read_too_near": share(pred < truth - TOO_NEAR, truth < seen_range),
        "placement_error_m": {"q25": quartiles[0], "median": quartiles[1], "q75": quartiles[2]},
        "recall_by_kind": by_kind if kinds is not None else None,
    }


def furniture_kinds(scene: Scene, points: np.ndarray, margin: float = 0.03) -> np.ndarray:
    """(P,) kind of the furniture part whose footprint (a box's, grown by ``margin`` metres) holds each of
    ``points`` ((P, 2) metres; the part's name without its trailing number), "other" where none does."""
    kinds = np.full(len(points), "other", dtype=object)
    for part in scene.parts:
        if part.kind != "furniture":
            continue
        for box in part.boxes:
            inside = np.all(np.abs(points - np.asarray(box.center[:2])) < np.asarray(box.size[:2]) / 2 + margin, 1)
            kinds[inside & (kinds == "other")] = part.name.rsplit("_", 1)[0]
    return kinds


def _markdown(metrics: dict) -> str:
    s = metrics["scores"]

    def f(v):
        return "-" if v is None else f"{v:.1f}"

    q, readout = s["placement_error_m"], metrics["quantile"]
    q_text = "-" if q["median"] is None else f"{q['median']:+.2f} m [{q['q25']:+.2f}, {q['q75']:+.2f}]"
    rows = [("recall of true sightings", f(s["recall"])),
            *((f"recall, furniture within {k} m", f(v)) for k, v in s["recall_within_m"].items()),
            *((f"recall, placed within {k} m", f(v)) for k, v in s["recall_placed_within_m"].items()),
            ("false sightings on floor-plan walls within range", f(s["false_on_plan_walls"])),
            ("false sightings, all columns without a true one", f(s["false_on_all"])),
            (f"read over {TOO_NEAR:g} m too near, columns with anything within range", f(s["read_too_near"])),
            ("placement error of true sightings, median [quartiles]", q_text),
            (f"mean depth error along the rays (capped at {metrics['seen_range'] + metrics['plan_margin']:g} m), "
             "all columns / within range", f"{metrics['depth_l1_m']:.3f} / {metrics['depth_l1_in_range_m']:.3f} m")]
    rows += [(f"recall, {kind} ({v['sightings']} sightings)", f(v["recall"]))
             for kind, v in (s.get("recall_by_kind") or {}).items()]
    lines = [f"## Obstacle sensor: {metrics['root']} ({metrics['split']} scenes)", "", "| score | % |", "|---|---|",
             *(f"| {a} | {b} |" for a, b in rows), "",
             f"{metrics['frames']} frames ({metrics['frames_per_scene']} per scene at most), {s['columns']} columns, "
             f"{s['true_sightings']} true sightings, {s['plan_wall_columns']} columns on a floor-plan wall within "
             f"{metrics['seen_range']:g} m. A sighting: nearer than {metrics['seen_range']:g} m and "
             f"{metrics['plan_margin']:g} m short of the floor plan's wall. Readout: "
             f"{'the bins mean' if readout is None else f'quantile {readout:g}'}. Checkpoint: {metrics['checkpoint']}."]
    return "\n".join(lines) + "\n"


def evaluate_obstacle_sensor(sensor, root: str | Path, out_dir: str | Path, split: str = "test",
                             frames_per_scene: int = 64, seen_range: float | None = None,
                             plan_margin: float | None = None, batch_size: int = 32, seed: int = 0,
                             checkpoint: str = "(in memory)") -> dict:
    """Score ``sensor`` (``read_frames``: B uint8 frames -> (B, N) metres along its columns' ``angles``, over
    ``fov`` degrees) on ``split`` scenes of the dataset at ``root`` (module doc); the sighting rule's
    ``seen_range`` and ``plan_margin`` (metres) default to ``model.inputs``' defaults."""
    if int(frames_per_scene) < 1 or int(batch_size) < 1:
        raise ValueError(f"frames_per_scene and batch_size must be >= 1, got {frames_per_scene}, {batch_size}")
    defaults = InputConfig()
    seen_range = float(defaults.seen_range if seen_range is None else seen_range)
    plan_margin = float(defaults.plan_margin if plan_margin is None else plan_margin)
    cap = seen_range + plan_margin
    reader = FloNaDataset(root)
    entries = reader.scenes(split)
    if not entries:
        raise DatasetError(f"no {split} scenes in {root}")
    angles = np.asarray(sensor.angles, float)
    reach = cap / np.cos(np.abs(angles).max()) + 0.1
    rng = np.random.default_rng(int(seed))
    preds, truths, walls, l1, kinds = [], [], [], [], []
    for entry in entries:
        name = entry.name
        meta = reader.scene_meta(name) or {}
        fov = meta.get("camera", {}).get("fov")
        if fov is not None and abs(float(fov) - sensor.fov) > 1e-6:
            raise ValueError(f"{checkpoint}: the sensor reads a {sensor.fov:g} deg view, the camera of {split} scene "
                             f"{name} has {float(fov):g} deg; score it on a world of its own camera")
        frame = reader.map_frame(name)
        obstacles = RayCaster(reader.trav_map(name), frame, reach)
        plan = RayCaster(reader.floor_plan(name), frame, reach)
        chosen, _, gt = sample_frames(reader, name, int(frames_per_scene), rng)
        rays = gt[:, 2:3] + angles[None]
        images = [reader.frame(name, k, i) for k, i in chosen]
        pred = np.concatenate([sensor.read_frames(images[b:b + int(batch_size)])
                               for b in range(0, len(images), int(batch_size))]).astype(np.float64)
        truth = obstacles.cast(gt[:, :2], rays)
        if "scene" in meta and kinds is not None:
            hits = gt[:, None, :2] + np.minimum(truth, reach)[..., None] * np.stack([np.cos(rays), np.sin(rays)], -1)
            kinds.append(furniture_kinds(Scene.from_dict(meta["scene"]), hits.reshape(-1, 2)).reshape(truth.shape))
        else:
            kinds = None  # official data: no parts to name
        preds.append(pred)
        truths.append(truth)
        walls.append(plan.cast(gt[:, :2], rays))
        l1.append(np.abs(np.minimum(pred, cap) - np.minimum(truth, cap)))
    pred, truth, wall, l1 = (np.concatenate(v) for v in (preds, truths, walls, l1))
    metrics = {"checkpoint": str(checkpoint), "root": str(root), "split": split,
               "scenes": [e.name for e in entries], "frames": int(len(pred)), "frames_per_scene": int(frames_per_scene),
               "seed": int(seed), "seen_range": seen_range, "plan_margin": plan_margin,
               "quantile": getattr(sensor, "quantile", None),
               "depth_l1_m": float(l1.mean()), "depth_l1_in_range_m": float(l1[truth < seen_range].mean()),
               "scores": sensor_scores(pred, truth, wall, seen_range, plan_margin,
                                       None if kinds is None else np.concatenate(kinds))}
    out_dir = Path(out_dir)
    text = _markdown(metrics)
    atomic_write_json(out_dir / "obstacle_sensor_metrics.json", metrics)
    atomic_write_text(out_dir / "obstacle_sensor.md", text)
    print(text)
    return metrics
