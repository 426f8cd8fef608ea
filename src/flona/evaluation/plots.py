"""Pictures of a rollout run: agent paths over the floor plan, the expert's path, the collisions."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flona.evaluation.episode import EpisodeSpec  # noqa: E402
from flona.evaluation.results import load_results  # noqa: E402
from flona.io import atomic_write_bytes  # noqa: E402
from flona.plotting import show_map, show_paths  # noqa: E402

FURNITURE_GREY = 190  # obstacles of the traversability map that the floor plan does not show


def plot_episodes(run_dir: str | Path, episodes: Sequence[EpisodeSpec], scenes: Mapping, out: str | Path | None = None,
                  columns: int = 4) -> Path:
    """One panel per episode of ``episodes`` found in ``run_dir``: the floor plan (furniture in light grey),
    the expert path (green; when the spec carries it), the agent's path (blue, dot at the start, cross at
    its end), collided states (red), the goal (star). Returns the PNG's path (default plots/episodes.png)."""
    done = load_results(run_dir, [e.key for e in episodes])
    n = len(done)
    if n == 0:
        raise ValueError("plot_episodes needs at least one episode")
    cols = min(columns, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False)
    for ax, spec, (record, states) in zip(axes.flat, episodes, done):
        assets = scenes[spec.scene]
        base = np.where(assets.trav_map == 0, FURNITURE_GREY, 255).astype(np.uint8)
        base[assets.floor_plan == 0] = 0
        show_map(ax, base, assets.frame, title=f"{spec.scene} traj {spec.traj}: {record['end_reason']}")
        if spec.expert_path is not None:
            show_paths(ax, [np.asarray(spec.expert_path)], colors=["tab:green"], label="expert")
        show_paths(ax, [states[:, :2]], colors=["tab:blue"], label="agent")
        hit = states[:, 4] > 0.5
        if hit.any():
            ax.plot(states[hit, 0], states[hit, 1], ".", color="tab:red", ms=5,
                    label=f"collisions ({int(hit.sum())})")
        ax.plot(*spec.goal, "*", color="gold", mec="k", ms=12, label="goal")
        ax.legend(loc="best", fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    out = Path(out) if out is not None else Path(run_dir) / "plots" / "episodes.png"
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    return out
