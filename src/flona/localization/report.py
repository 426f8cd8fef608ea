"""The offline localizer evaluation's table and figures (``localization.md``, ``localization_recall.png``,
``localization_sequential.png``), next to F3Loc's published numbers."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from flona.io import atomic_write_bytes

# F3Loc (CVPR 2024), Gibson(f), monocular: single-frame recall in %, sequential success at 1 m after 100 steps.
PUBLISHED_F3LOC = {"recall_0.1m": 4.7, "recall_0.5m": 28.6, "recall_1m": 36.6, "recall_1m_30deg": 35.1,
                   "sequential_1m_step_100": 89.0}
RECALL_KEYS = ("recall_0.1m", "recall_0.5m", "recall_1m", "recall_1m_30deg")
SEQUENTIAL_THRESHOLD = 1.0  # metres
FRAME_SPACING = 0.045  # metres between trajectory frames (FloNa data), for the table's caption only


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def markdown_table(metrics: dict) -> str:
    """The paper-shaped table of a ``localization_metrics.json`` dict, next to F3Loc's published numbers."""
    seq = metrics["sequential"]
    step = seq["steps"]
    rows = [("this localizer", metrics["single_frame"], seq["success"][-1]),
            ("oracle: exact floor-plan depths, same matching and filter", metrics["oracle"]["single_frame"],
             metrics["oracle"]["sequential"]["final"])]
    fused = metrics.get("fused")
    if fused:
        what = f"{fused['frames']} frames fused ({fused['spacing']} apart)"
        rows += [(f"this localizer, {what}", fused["single_frame"], None),
                 (f"oracle, {what}", fused["oracle"], None)]
    rows += [("uniform random pose on the floor", metrics["random_floor"], None),
             ("F3Loc, Gibson(f), monocular (published)", PUBLISHED_F3LOC, PUBLISHED_F3LOC["sequential_1m_step_100"])]
    lines = [f"## Localization: {metrics['root']} ({metrics['split']} scenes)", "",
             "| method | R@0.1 m | R@0.5 m | R@1 m | R@1 m, 30° | "
             f"sequential success @1 m (step {step}; F3Loc: 100) |",
             "|---|---|---|---|---|---|"]
    for label, rec, final in rows:
        lines.append(f"| {label} | " + " | ".join(_fmt(rec[k]) for k in RECALL_KEYS) + f" | {_fmt(final)} |")
    lines += ["", f"Recall in % of {metrics['frames']} frames ({metrics['frames_per_scene']} per scene at most, "
              f"{len(metrics['scenes'])} scenes), each localized alone; mean column-depth error "
              f"{metrics['depth_l1_m']:.3f} m. The oracle row feeds the same matching and filter the exact "
              f"floor-plan depths of the true pose (temperature {metrics['oracle']['temperature']:.3g} m, "
              f"calibrated for them): what a perfect depth network would reach. "
              f"Sequential: % of {seq['sequences']} sequences of {step} steps "
              f"({seq['stride']} frame(s) apart, about {seq['stride'] * FRAME_SPACING:.3f} m per step) within "
              f"{seq['threshold_m']:g} m, filtered from a uniform belief with ground-truth odometry (likelihood "
              f"exp(-L1 / {metrics['temperature']:g} m)). "
              f"Checkpoint: {metrics['checkpoint']}. F3Loc's numbers are on Gibson, not on this dataset."]
    return "\n".join(lines) + "\n"


def _save_figure(fig, out: str | Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    return Path(out)


def _axes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    return fig, ax


def plot_sequential(success: np.ndarray, out: str | Path, oracle: np.ndarray | None = None) -> Path:
    """PNG of sequential success (%) against the step (and the oracle's), with F3Loc's published value."""
    fig, ax = _axes()
    ax.plot(np.arange(1, len(success) + 1), success, color="tab:blue", label="this localizer")
    if oracle is not None:
        ax.plot(np.arange(1, len(oracle) + 1), oracle, color="tab:green", ls="--", label="oracle (exact depths)")
    ax.plot([100], [PUBLISHED_F3LOC["sequential_1m_step_100"]], "*", color="tab:orange", ms=12,
            label="F3Loc, Gibson (published)")
    ax.set_xlabel("step")
    ax.set_ylabel(f"success @{SEQUENTIAL_THRESHOLD:g} m [%]")
    ax.legend(loc="lower right", fontsize=8)
    return _save_figure(fig, out)


def plot_recall(curves: dict, out: str | Path) -> Path:
    """PNG of single-frame recall (%) against the distance threshold (m) for the network, the oracle and a
    random pose (``metrics["recall_curve"]``), with F3Loc's published recalls."""
    fig, ax = _axes()
    x = curves["thresholds_m"]
    for key, label, style in (("network", "this localizer", dict(color="tab:blue")),
                              ("oracle", "oracle (exact depths)", dict(color="tab:green", ls="--")),
                              ("random", "uniform random pose", dict(color="tab:gray", ls=":"))):
        ax.plot(x, curves[key], label=label, **style)
    ax.plot([0.1, 0.5, 1.0], [PUBLISHED_F3LOC[k] for k in RECALL_KEYS[:3]], "*", color="tab:orange", ms=10,
            label="F3Loc, Gibson (published)")
    ax.set_xlabel("distance threshold [m]")
    ax.set_ylabel("single-frame recall [%]")
    ax.legend(loc="lower right", fontsize=8)
    return _save_figure(fig, out)
