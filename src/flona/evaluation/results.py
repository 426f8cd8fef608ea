"""The evaluation run dir (DESIGN 1.4): trajectories, episodes.jsonl, metrics.json and the Markdown table.

- ``trajectories/<Scene>_traj_<k>.txt``: the state log, rows ``x y hx hy collision`` (np.savetxt, with
  17 significant digits so that reading it back gives the very numbers the metrics were computed from);
- ``episodes.jsonl``: one ``EpisodeResult.record()`` per line, in the order the episodes ended; an episode
  is complete once its line is there (its trajectory is written first);
- ``metrics.json`` / ``metrics.md``: computed from those two alone (``recompute_metrics`` redoes it).
Every file is replaced atomically, so an interrupted run leaves complete files to resume from.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from flona.evaluation.episode import EpisodeResult
from flona.evaluation.metrics import COLLISIONS_TAU_D, TAU_C, TAU_D, NavigationMetrics
from flona.io import atomic_write_json, atomic_write_text

TRAJECTORIES = "trajectories"
EPISODES = "episodes.jsonl"
METRICS = "metrics.json"
TABLE = "metrics.md"


def trajectory_file(run_dir: str | Path, scene: str, traj: int) -> Path:
    return Path(run_dir) / TRAJECTORIES / f"{scene}_traj_{int(traj)}.txt"


def save_states(path: str | Path, states: np.ndarray) -> None:
    buf = io.StringIO()
    np.savetxt(buf, np.asarray(states, dtype=np.float64), fmt=["%.17g"] * 4 + ["%d"])
    atomic_write_text(path, buf.getvalue())


def load_states(path: str | Path) -> np.ndarray:
    """(T, 5) float64 state log of one episode."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"trajectory file not found: {path}")
    return np.loadtxt(path, dtype=np.float64, ndmin=2)


def _read_records(run_dir: str | Path) -> list[dict]:
    path = Path(run_dir) / EPISODES
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def completed_episodes(run_dir: str | Path) -> dict[tuple[str, int], dict]:
    """(scene, traj) -> episodes.jsonl record of every episode that finished in ``run_dir``."""
    return {(r["scene"], int(r["traj"])): r for r in _read_records(run_dir)}


class ResultsWriter:
    """Writes each finished episode: its trajectory, then episodes.jsonl rewritten with one more line.
    ``fresh`` removes earlier results (trajectories, episodes.jsonl, metrics) from ``run_dir`` first."""

    def __init__(self, run_dir: str | Path, fresh: bool = False):
        self.run_dir = Path(run_dir)
        if fresh:
            for name in (EPISODES, METRICS, TABLE):
                (self.run_dir / name).unlink(missing_ok=True)
            for path in (self.run_dir / TRAJECTORIES).glob("*_traj_*.txt"):
                path.unlink()
        self.lines = [json.dumps(r) for r in _read_records(self.run_dir)]
        self.done = completed_episodes(self.run_dir)

    def add(self, result: EpisodeResult) -> None:
        save_states(trajectory_file(self.run_dir, result.spec.scene, result.spec.traj), result.states)
        record = result.record()
        self.lines.append(json.dumps(record))
        atomic_write_text(self.run_dir / EPISODES, "\n".join(self.lines) + "\n")
        self.done[result.spec.key] = record


def load_results(run_dir: str | Path, keys: Iterable[tuple[str, int]] | None = None) -> list[tuple[dict, np.ndarray]]:
    """(record, states) of the finished episodes (all, or those of ``keys`` in that order)."""
    done = completed_episodes(run_dir)
    if keys is None:
        keys = list(done)
    missing = [k for k in keys if k not in done]
    if missing:
        raise ValueError(f"{len(missing)} episode(s) have no result in {run_dir}, e.g. {missing[:3]}")
    return [(done[k], load_states(trajectory_file(run_dir, *k))) for k in keys]


def _key(value: float) -> str:
    return "inf" if math.isinf(value) else f"{value:g}"


def compute_metrics(run_dir: str | Path, method: str = "", tau_d: Sequence[float] = TAU_D,
                    tau_c: Sequence[float] = TAU_C, keys: Iterable[tuple[str, int]] | None = None) -> dict:
    """The metrics.json dict of the episodes in ``run_dir`` (all, or those of ``keys``)."""
    metric = NavigationMetrics(tau_d, tau_c)
    # in episode order, whatever order they were written in: float sums then agree to the last digit
    for record, states in sorted(load_results(run_dir, keys), key=lambda rs: (rs[0]["scene"], rs[0]["traj"])):
        metric.update([states], [record["goal"]], [record["shortest_path_length"]])
    values = {k: v.double().cpu().numpy() for k, v in metric.compute().items()}
    grid = {name: {_key(d): {_key(c): float(values[name][i, j]) for j, c in enumerate(metric.tau_c)}
                   for i, d in enumerate(metric.tau_d)} for name in ("sr", "spl", "soft_spl")}
    grid.update({name: {_key(d): {_key(c): [float(v) for v in values[name][i, j]] for j, c in enumerate(metric.tau_c)}
                        for i, d in enumerate(metric.tau_d)} for name in ("sr_ci", "spl_ci")})
    mean = {_key(c): (None if np.isnan(v) else float(v)) for c, v in zip(metric.tau_c, values["mean_collisions"])}
    return {"method": method, "episodes": int(values["episodes"]), "tau_d": list(metric.tau_d),
            "tau_c": [_key(c) if math.isinf(c) else int(c) if float(c).is_integer() else c for c in metric.tau_c],
            **grid, "mean_collisions": mean, "mean_collisions_tau_d": COLLISIONS_TAU_D}


def markdown_table(metrics: dict) -> str:
    """The paper's table shape: rows tau_c, columns SR and SPL (%) at each tau_d; then the 95 % intervals at
    tau_d = 0.3 and mean collisions."""
    ds = list(metrics["sr"])
    cs = list(metrics["mean_collisions"])
    head = ["tau_c"] + [f"SR {d}" for d in ds] + [f"SPL {d}" for d in ds]
    lines = [f"### {metrics['method'] or 'method'} ({metrics['episodes']} episodes)", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cs:
        cells = [f"{metrics['sr'][d][c]:.1f}" for d in ds] + [f"{metrics['spl'][d][c]:.2f}" for d in ds]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    d = _key(COLLISIONS_TAU_D)
    if "sr_ci" in metrics and d in metrics["sr_ci"]:
        lines += ["", f"95 % intervals at tau_d = {d} (SR: Wilson; SPL: normal)", "",
                  "| tau_c | SR | SPL |", "|---|---|---|"]
        lines += [f"| {c} | [{metrics['sr_ci'][d][c][0]:.1f}, {metrics['sr_ci'][d][c][1]:.1f}] | "
                  f"[{metrics['spl_ci'][d][c][0]:.1f}, {metrics['spl_ci'][d][c][1]:.1f}] |" for c in cs]
    lines += ["", f"Mean collisions of successful episodes (tau_d = {metrics['mean_collisions_tau_d']:g})", "",
              "| tau_c | " + " | ".join(cs) + " |", "|" + "---|" * (len(cs) + 1),
              "| collisions | " + " | ".join("-" if metrics["mean_collisions"][c] is None
                                             else f"{metrics['mean_collisions'][c]:.2f}" for c in cs) + " |"]
    return "\n".join(lines) + "\n"


def scalars(metrics: dict, prefix: str = "rollout/") -> dict[str, float]:
    """metrics.json flattened for loggers: ``<prefix>sr/tau_d=0.3/tau_c=50`` -> percent, and so on
    (mean collisions without successes are left out)."""
    out = {f"{prefix}{name}/tau_d={d}/tau_c={c}": v for name in ("sr", "spl", "soft_spl")
           for d, row in metrics[name].items() for c, v in row.items()}
    out.update({f"{prefix}mean_collisions/tau_c={c}": v
                for c, v in metrics["mean_collisions"].items() if v is not None})
    out[f"{prefix}episodes"] = float(metrics["episodes"])
    return out


def write_metrics(run_dir: str | Path, metrics: dict) -> None:
    atomic_write_json(Path(run_dir) / METRICS, metrics)
    atomic_write_text(Path(run_dir) / TABLE, markdown_table(metrics))


def recompute_metrics(run_dir: str | Path) -> dict:
    """metrics.json's numbers again from trajectories/ and episodes.jsonl alone (method and grid are taken
    from metrics.json when it exists, else the defaults). Does not write anything."""
    path = Path(run_dir) / METRICS
    old = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    tau_c = [float(c) for c in old.get("tau_c", TAU_C)]
    return compute_metrics(run_dir, old.get("method", ""), old.get("tau_d", TAU_D), tau_c)
