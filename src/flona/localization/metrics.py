"""Localization metrics (F3Loc): recall at position thresholds, with and without an orientation bound,
and the sequential success rate over time. Distances are planar (x, y) metres, angles degrees;
recalls and success rates are percentages as in the papers' tables."""

from __future__ import annotations

import numpy as np

RECALL_THRESHOLDS = (0.1, 0.5, 1.0)  # metres
ORIENTED_RECALL = (1.0, 30.0)  # metres, degrees


def _poses(p: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3) [x, y, yaw], got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} contains NaN or inf")
    return p


def pose_errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) predicted and true poses [x, y, yaw] -> (position error (N,) metres, yaw error (N,) degrees
    in [0, 180])."""
    pred, gt = _poses(pred, "pred"), _poses(gt, "gt")
    if pred.shape != gt.shape:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} differ in shape")
    dist = np.hypot(pred[:, 0] - gt[:, 0], pred[:, 1] - gt[:, 1])
    dyaw = np.abs((pred[:, 2] - gt[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    return dist, np.degrees(dyaw)


def _label(metres: float) -> str:
    return f"{metres:g}m"


def recall(pred: np.ndarray, gt: np.ndarray, thresholds=RECALL_THRESHOLDS,
           oriented=ORIENTED_RECALL) -> dict[str, float]:
    """Percent of poses within each distance threshold, and within ``oriented`` = (metres, degrees).

    Keys: ``recall_0.1m``, ``recall_0.5m``, ``recall_1m``, ``recall_1m_30deg`` (for the defaults).
    """
    dist, dyaw = pose_errors(pred, gt)
    if len(dist) == 0:
        raise ValueError("recall of an empty set of poses")
    out = {f"recall_{_label(t)}": float(100.0 * np.mean(dist < t)) for t in thresholds}
    if oriented is not None:
        metres, degrees = oriented
        out[f"recall_{_label(metres)}_{degrees:g}deg"] = float(100.0 * np.mean((dist < metres) & (dyaw < degrees)))
    return out


def recall_curve(pred: np.ndarray, gt: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """(T,) percent of the (N, 3) poses ``pred`` within each of the (T,) distance ``thresholds`` (metres)
    of ``gt``: the recall against the threshold, as a figure shows it."""
    dist, _ = pose_errors(pred, gt)
    if len(dist) == 0:
        raise ValueError("recall of an empty set of poses")
    return 100.0 * np.mean(dist[None, :] < np.asarray(thresholds, dtype=np.float64)[:, None], axis=1)


def sequential_success(errors: np.ndarray, threshold: float = 1.0) -> np.ndarray:
    """(S, T) position errors (metres) of S filtered sequences at T steps -> (T,) percent of sequences
    whose estimate lies within ``threshold`` at each step (F3Loc reports the value after 100 steps)."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.ndim != 2 or errors.shape[0] == 0:
        raise ValueError(f"errors must be (S, T) with S > 0, got shape {errors.shape}")
    if np.isnan(errors).any():
        raise ValueError("errors contain NaN")
    return 100.0 * np.mean(errors < threshold, axis=0)
