"""A generated world read the way the authors' released code reads the data (FACTS 2 and 7), written here from
that description: their training loader's items and batches, and the trajectory files their evaluation reads.

The loader: a frame t and a goal g in [t + 32, T - 3], the distance label g - t, the actions the next 32 positions
in the robot frame (yaw from the heading point) in units of the 0.045 m frame spacing, as per-step deltas scaled
to [-1, 1] with min [-2.5, -4] and max [5, 4]; 3 context frames and the current one, 96 x 96 images; the floor
plan ``floorplan.png`` opened as it is and stacked with the current RGB frame into 6 channels; episodes of 38
frames or fewer dropped. The evaluation: the start, goal and expert path of every test pair from its
``traj_<k>/traj_<k>.npy``; ``map.png`` a 3-channel image as released."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from PIL import Image

CONTEXT, HORIZON, END_SLACK, MIN_FRAMES = 3, 32, 3, 38
SPACING, SIZE = 0.045, 96
ACTION_MIN, ACTION_MAX = np.array([-2.5, -4.0]), np.array([5.0, 4.0])
MEAN, STD = np.array([0.485, 0.456, 0.406]), np.array([0.229, 0.224, 0.225])


def opened(path: Path) -> np.ndarray:
    """The image as PIL opens it, with no conversion: what a loader that never converts gets."""
    with Image.open(path) as image:
        return np.asarray(image)


def as_input(image: np.ndarray) -> np.ndarray:
    """(H, W, C) uint8 -> (C, 96, 96) float32, ImageNet-normalised (needs C = 3)."""
    resized = cv2.resize(image, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    return ((resized / 255.0 - MEAN) / STD).transpose(2, 0, 1).astype(np.float32)


def scenes_dir(root: Path) -> Path:
    (found,) = [p for p in root.glob("scenes_*") if p.is_dir()]
    return found


def index(root: Path) -> list[tuple[Path, np.ndarray, int]]:
    """(trajectory folder, trajectory, t) of every item of the train split."""
    items = []
    for scene in sorted((scenes_dir(root) / "train").iterdir()):
        for folder in sorted(scene.glob("traj_*")):
            traj = np.load(folder / f"{folder.name}.npy")
            if len(traj) <= MIN_FRAMES:
                continue
            items += [(folder, traj, t) for t in range(CONTEXT, len(traj) - END_SLACK - HORIZON + 1)]
    return items


def item(folder: Path, traj: np.ndarray, t: int, rng: np.random.Generator) -> dict:
    g = int(rng.integers(t + HORIZON, len(traj) - END_SLACK + 1))  # in [t + 32, T - 3]
    frames = [opened(folder / f"{i:05d}.png") for i in range(t - CONTEXT, t + 1)]
    plan = opened(folder.parent / "floorplan.png")
    x, y, hx, hy = traj[t]
    yaw = np.arctan2(hy - y, hx - x)
    rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])  # world -> robot frame
    waypoints = (traj[t + 1:t + 1 + HORIZON, :2] - traj[t, :2]) @ rot.T / SPACING
    deltas = np.diff(np.concatenate([np.zeros((1, 2)), waypoints]), axis=0)
    return {"obs": np.concatenate([as_input(f) for f in frames]),  # (3 * (context + 1), 96, 96)
            "plan_obs": np.concatenate([as_input(frames[-1]), as_input(plan)]),  # (6, 96, 96)
            "actions": 2 * (deltas - ACTION_MIN) / (ACTION_MAX - ACTION_MIN) - 1,  # (32, 2)
            "distance": g - t,
            "pose": np.concatenate([traj[t, :2], traj[g, :2], traj[t, 2:]]) / SPACING,  # current, goal, heading
            "heading": np.hypot(hx - x, hy - y)}


def test_the_authors_training_loader_builds_batches_their_training_accepts(micro_world):
    items = index(micro_world)
    assert items, "no train episode longer than 38 frames"
    for folder, traj in {str(f): (f, tr) for f, tr, _ in items}.values():  # it reads frame i for every pose i
        assert sorted(p.name for p in folder.glob("[0-9]*.png")) == [f"{i:05d}.png" for i in range(len(traj))]
    plan = opened(Path(items[0][0]).parent / "floorplan.png")
    assert plan.ndim == 3 and plan.shape[2] == 3 and plan.dtype == np.uint8  # 3 channels: [RGB, plan] is 6
    rng = np.random.default_rng(0)
    chosen = [items[i] for i in rng.choice(len(items), 16, replace=False)]
    batch = [item(*c, rng) for c in chosen]
    collated = {k: torch.as_tensor(np.stack([b[k] for b in batch])) for k in batch[0]}
    assert collated["obs"].shape == (16, 3 * (CONTEXT + 1), SIZE, SIZE)
    assert collated["plan_obs"].shape == (16, 6, SIZE, SIZE)
    assert collated["actions"].shape == (16, HORIZON, 2) and collated["pose"].shape == (16, 6)
    assert all(torch.isfinite(v.double()).all() for v in collated.values())
    # the scaling their model was trained with holds every step of the data
    assert collated["actions"].min() >= -1 and collated["actions"].max() <= 1
    # one step ahead is about one frame spacing forward in the robot frame
    first = np.stack([b["actions"][0] for b in batch])
    forward = (first[:, 0] + 1) / 2 * (ACTION_MAX[0] - ACTION_MIN[0]) + ACTION_MIN[0]
    assert np.all(np.abs(forward - 1.0) < 0.35)
    d = collated["distance"]
    assert d.dtype == torch.int64 and d.min() >= HORIZON
    assert all(b["distance"] <= len(c[1]) - END_SLACK - c[2] for b, c in zip(batch, chosen))
    assert min(b["heading"] for b in batch) > 0  # a yaw from the heading point at every item


def test_every_test_pair_has_the_trajectory_file_the_authors_evaluation_reads(micro_world):
    test = scenes_dir(micro_world) / "test"
    scenes = sorted(p for p in test.iterdir() if p.is_dir())
    assert scenes
    for scene in scenes:
        pairs = json.loads((scene / "test_episodes.json").read_text())
        # their evaluation walks the traj_<k>/ folders of a test scene: one per pair, no more
        assert sorted(int(p.name[5:]) for p in scene.glob("traj_*")) == sorted(p["traj"] for p in pairs)
        for pair in pairs:
            traj = np.load(scene / f"traj_{pair['traj']}" / f"traj_{pair['traj']}.npy")
            assert traj.ndim == 2 and traj.shape[1] == 4 and len(traj) >= 2 and np.isfinite(traj).all()
            assert np.allclose(traj[0, :2], pair["start"]) and np.allclose(traj[-1, :2], pair["goal"])
            length = np.linalg.norm(np.diff(traj[:, :2], axis=0), axis=1).sum()  # SPL's l in their script
            assert length == pytest.approx(pair["expert_path_length"], rel=1e-6)
        name = scene.name.rsplit("_", 1)[0]  # floor 0: trav_maps/<Scene>/
        plan = opened(micro_world / "trav_maps" / name / "map.png")
        assert plan.ndim == 3 and plan.shape[2] == 3
        assert np.array_equal(plan[..., 0], plan[..., 1]) and np.array_equal(plan[..., 0], plan[..., 2])
