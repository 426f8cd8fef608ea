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
from flona.evaluation.metrics import MetricsConfig, NavigationMetrics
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


def grid_key(value: float) -> str:
    """The metrics.json key of a tau_d or tau_c value: "0.3", "50", "inf"."""
    return "inf" if math.isinf(value) else f"{value:g}"


def spl_lengths(records: Sequence[dict], spl_length: str, run_dir: str | Path = "") -> list[float]:
    """SPL's l of each episodes.jsonl record: the geodesic (``shortest_path_length``) or the expert's length."""
    if any("expert_path_length" not in r for r in records):  # written before the geodesic was stored
        raise ValueError(f"{Path(run_dir) / EPISODES} was written by an older flona (its shortest_path_length is the "
                         "expert's path length): evaluate again into a new run dir")
    key = "shortest_path_length" if spl_length == "geodesic" else "expert_path_length"
    lengths = [r[key] for r in records]
    if any(v is None for v in lengths):
        raise ValueError(f"metrics.spl_length={spl_length}: episodes in {run_dir} carry no {key}")
    return [float(v) for v in lengths]


SUBSETS = {"route_blocked": True, "route_clear": False}  # episodes whose floor-plan route runs into furniture


def compute_metrics(run_dir: str | Path, method: str = "", config: MetricsConfig | None = None,
                    keys: Iterable[tuple[str, int]] | None = None) -> dict:
    """The metrics.json dict of the episodes in ``run_dir`` (all, or those of ``keys``), scored by ``config``;
    ``subsets`` holds the same numbers for the episodes whose floor-plan route is blocked by furniture and for
    the others (where the episodes say, ``route_blocked``)."""
    config = config or MetricsConfig()
    # in episode order, whatever order they were written in: float sums then agree to the last digit
    done = sorted(load_results(run_dir, keys), key=lambda rs: (rs[0]["scene"], rs[0]["traj"]))
    out = {"method": method, **_summary(done, config, run_dir), "metrics_config": config.record()}
    if done and all(r.get("route_blocked") is not None for r, _ in done):
        out["subsets"] = {name: _summary([d for d in done if d[0]["route_blocked"] == flag], config, run_dir)
                          for name, flag in SUBSETS.items()}
    return out


def _summary(done: list[tuple[dict, np.ndarray]], config: MetricsConfig, run_dir: str | Path) -> dict:
    """Counts, the (tau_d, tau_c) grids with their intervals and mean collisions of (record, states) pairs."""
    metric = NavigationMetrics(config)
    records = [r for r, _ in done]
    if done:
        metric.update([s for _, s in done], [r["goal"] for r in records],
                      spl_lengths(records, config.spl_length, run_dir), [r["scene"] for r in records])
    values = {k: v.double().cpu().numpy() for k, v in metric.compute().items()}

    def cells(name: str):
        return {grid_key(d): {grid_key(c): _number(values[name][i, j]) for j, c in enumerate(config.tau_c)}
                for i, d in enumerate(config.tau_d)}

    per_c = lambda name: {grid_key(c): _number(v) for c, v in zip(config.tau_c, values[name])}  # noqa: E731
    return {"episodes": int(values["episodes"]), "scenes": len({r["scene"] for r in records}),
            "tau_d": list(config.tau_d), "tau_c": [grid_key(c) if math.isinf(c) else int(c) if float(c).is_integer()
                                                  else c for c in config.tau_c],
            **{name: cells(name) for name in ("sr", "spl", "soft_spl", "sr_ci", "spl_ci", "sr_ci_scene",
                                              "spl_ci_scene")},
            "mean_collisions": per_c("mean_collisions"), "mean_collisions_ci": per_c("mean_collisions_ci"),
            "mean_collisions_tau_d": config.collisions_tau_d}


def _number(v):
    """A JSON value of a float or an array of them: NaN (no value) becomes None."""
    if np.ndim(v):
        return None if np.isnan(v).any() else [float(x) for x in v]
    return None if np.isnan(v) else float(v)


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
    d = grid_key(metrics["mean_collisions_tau_d"])
    lines += ["", f"95 % intervals at tau_d = {d} (SR: Wilson; SPL: normal; both also by a bootstrap over the "
              f"{metrics['scenes']} scenes, episodes of one scene being correlated)", "",
              "| tau_c | SR | SR, by scene | SPL | SPL, by scene |", "|---|---|---|---|---|"]
    lines += [f"| {c} | " + " | ".join(interval(metrics[k][d][c]) for k in ("sr_ci", "sr_ci_scene", "spl_ci",
                                                                            "spl_ci_scene")) + " |" for c in cs]
    mean = metrics["mean_collisions"]
    lines += ["", f"Mean collisions of successful episodes (tau_d = {d}; interval by scene)", "",
              "| tau_c | " + " | ".join(cs) + " |", "|" + "---|" * (len(cs) + 1),
              "| collisions | " + " | ".join("-" if mean[c] is None else f"{mean[c]:.2f} "
                                             f"{interval(metrics['mean_collisions_ci'][c], 2)}" for c in cs) + " |"]
    if "subsets" in metrics:
        sub = metrics["subsets"]
        lines += ["", f"SR / SPL at tau_d = {d} of the episodes whose floor-plan route runs into furniture "
                  "(route_blocked) and of the others (route_clear)", "",
                  "| subset | episodes | " + " | ".join(f"tau_c {c}" for c in cs) + " |", "|" + "---|" * (len(cs) + 2)]
        lines += [f"| {name} | {m['episodes']} | " + " | ".join(f"{m['sr'][d][c]:.1f} / {m['spl'][d][c]:.1f}"
                                                                for c in cs) + " |" for name, m in sub.items()]
    return "\n".join(lines) + "\n"


def interval(ci: list[float] | None, digits: int = 1) -> str:
    """``[low, high]``, or ``-`` where there is none (a bootstrap over fewer than 2 scenes)."""
    return "-" if ci is None else f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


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
    """metrics.json's numbers again from trajectories/ and episodes.jsonl alone (method and scoring are taken
    from metrics.json when it exists, else the defaults). Does not write anything."""
    path = Path(run_dir) / METRICS
    old = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    return compute_metrics(run_dir, old.get("method", ""), MetricsConfig(**old.get("metrics_config", {})))
