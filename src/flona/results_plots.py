"""The figures of ``notebooks/results.ipynb``: a folder of evaluation run dirs, found and drawn.

The folder is anything that holds evaluation run dirs, at any depth: ``make run``'s
``outputs/quickstart/<time>/``, a study's ``outputs/study/<name>/jobs/``, a multirun's
``outputs/evaluate-multirun/<time>/``. A navigation run dir holds ``metrics.json`` (DESIGN 1.4), a localizer's
``localization_metrics.json``.

- ``find_runs``: the navigation and localizer runs under a folder, named by their paths relative to it;
- ``sr_spl_against_tau_c``: SR and SPL against the collision budget, one line per run, with the 95 % intervals
  over the episodes (Wilson / normal) as error bars and the scene-level bootstrap intervals as bands;
- ``episode_paths``: a run's episodes over the floor plan (``flona.evaluation.plots.plot_episodes`` when the
  run's dataset is found, else the run's own ``plots/episodes.png``);
- ``paired_comparison``: two runs of the same episodes pair by pair (``flona.evaluation.comparison``);
- ``localizer_recall``: a localizer's single-frame recall curve (``flona.localization.report.plot_recall``).

Every function writes a PNG and returns its path; nothing here changes a run dir.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

from flona.config import CONFIG_DIR  # noqa: E402
from flona.evaluation.comparison import PairedCell, compare_runs  # noqa: E402
from flona.evaluation.results import EPISODES, METRICS  # noqa: E402
from flona.study.figures import copy_path_plots, errorbar, save_figure  # noqa: E402
from flona.study.tables import NAMES, Estimate, estimate  # noqa: E402

REPO = Path(CONFIG_DIR).parent
LOCALIZATION = "localization_metrics.json"
ENV_RESULTS = "FLONA_RESULTS"  # the folder the notebook reads
ENV_DATA = "FLONA_DATA"  # the dataset the runs were evaluated on (default: the runs' .hydra/config.yaml)
# The pair the notebook compares when it is not told: the first of these whose methods are both there.
PAIRS = (("loc_gt", "route_gt"), ("loc_gt", "loc_astar_gt"), ("route_gt", "loc_astar_gt"))


@dataclass(frozen=True)
class Run:
    """An evaluation run dir: ``name`` its path relative to the folder searched, ``method`` the experiment."""

    name: str
    method: str
    path: Path

    @property
    def label(self) -> str:
        return NAMES.get(self.method, self.method)


@dataclass(frozen=True)
class Runs:
    folder: Path
    navigation: list[Run]
    localization: list[Run]

    def by_method(self, method: str) -> Run | None:
        """The first navigation run of ``method`` (by name), or None."""
        return next((r for r in self.navigation if r.method == method), None)

    def by_name(self, name: str) -> Run:
        for run in self.navigation:
            if run.name == name:
                return run
        raise KeyError(f"no evaluation run {name!r} under {self.folder}; there are "
                       f"{[r.name for r in self.navigation]}")


def results_dir(environ=os.environ) -> Path:
    """The folder to read: ``$FLONA_RESULTS`` if set, else the newest ``make run`` output
    (``outputs/quickstart/<time>``) that holds evaluations, else ``outputs/study/quick/jobs``."""
    if environ.get(ENV_RESULTS):
        return Path(environ[ENV_RESULTS])
    quick = sorted((p for p in (REPO / "outputs" / "quickstart").glob("*") if any(p.rglob(METRICS))),
                   key=lambda p: p.name)
    if quick:
        return quick[-1]
    study = REPO / "outputs" / "study" / "quick" / "jobs"
    if study.is_dir():
        return study
    raise FileNotFoundError(f"no evaluation runs found: run `make run` (writes outputs/quickstart/<time>/) or set "
                            f"{ENV_RESULTS} to a folder of evaluation run dirs")


def _run(path: Path, folder: Path, method: str | None = None) -> Run:
    if method is None:
        method = str(json.loads((path / METRICS).read_text(encoding="utf-8")).get("method") or "?")
    return Run(str(path.relative_to(folder)) if path != folder else path.name, method, path)


def find_runs(folder: str | Path) -> Runs:
    """Every run dir under ``folder`` (``folder`` itself included), sorted by name; refuses a folder with none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder} is not a folder ({ENV_RESULTS} names a folder of evaluation run dirs)")
    navigation = [_run(p.parent, folder) for p in sorted(folder.rglob(METRICS)) if (p.parent / EPISODES).is_file()]
    localization = [_run(p.parent, folder, "localizer") for p in sorted(folder.rglob(LOCALIZATION))]
    if not navigation and not localization:
        raise FileNotFoundError(f"no {METRICS} or {LOCALIZATION} under {folder}")
    return Runs(folder, navigation, localization)


def default_pair(runs: Runs, names: str | None = None) -> tuple[Run, Run] | None:
    """The two runs to compare: ``names`` ("RUN_A,RUN_B", names relative to the folder), else the first pair of
    ``PAIRS`` found, else the first two runs; None with fewer than two."""
    if names:
        a, b = (n.strip() for n in names.split(","))
        return runs.by_name(a), runs.by_name(b)
    for a, b in PAIRS:
        if runs.by_method(a) and runs.by_method(b):
            return runs.by_method(a), runs.by_method(b)
    return tuple(runs.navigation[:2]) if len(runs.navigation) >= 2 else None


def _labels(runs: list[Run]) -> list[str]:
    """Each run's method name, with its run dir's name where two share a method."""
    counts = {}
    for r in runs:
        counts[r.label] = counts.get(r.label, 0) + 1
    return [r.label if counts[r.label] == 1 else f"{r.label} ({r.name})" for r in runs]


def _scene_band(ax: plt.Axes, xs: list[float], intervals: list, color) -> None:
    """The scene-level bootstrap intervals as a band (left out where metrics.json has none: one scene)."""
    if all(ci is not None for ci in intervals):
        ax.fill_between(xs, [ci[0] for ci in intervals], [ci[1] for ci in intervals], color=color, alpha=0.12)


def sr_spl_against_tau_c(runs: list[Run], out: str | Path, tau_d: str = "0.3") -> Path:
    """SR and SPL (%) against tau_c, one line per run: 95 % intervals over the episodes as error bars, the
    intervals of a bootstrap over the scenes (``sr_ci_scene``, ``spl_ci_scene``) as bands."""
    if not runs:
        raise ValueError("sr_spl_against_tau_c needs at least one evaluation run")
    metrics = [json.loads((r.path / METRICS).read_text(encoding="utf-8")) for r in runs]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, name in zip(axes, ("sr", "spl")):
        for i, (m, label) in enumerate(zip(metrics, _labels(runs))):
            cs = list(m[name][tau_d])
            offset = (i - (len(runs) - 1) / 2) * 0.06  # side by side, so the intervals stay readable
            xs = [j + offset for j in range(len(cs))]
            color = f"C{i % 10}"
            errorbar(ax, xs, [estimate(m, name, tau_d, c) for c in cs], label=label, color=color)
            _scene_band(ax, xs, [m.get(f"{name}_ci_scene", {}).get(tau_d, {}).get(c) for c in cs], color)
        ax.set_xticks(range(len(cs)), cs)
        ax.set(xlabel="collision budget tau_c", ylabel=f"{name.upper()} % at tau_d = {tau_d} m", ylim=(0, 100))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("bars: 95 % over the episodes (SR Wilson, SPL normal); bands: 95 % by a bootstrap over the scenes",
                 fontsize=9)
    save_figure(fig, Path(out))
    return Path(out)


def dataset_root(run_dir: str | Path, environ=os.environ) -> Path | None:
    """The dataset a run was evaluated on: ``$FLONA_DATA``, else ``data.root`` of the run's
    ``.hydra/config.yaml`` (relative to the working directory or to the repository); None if not found."""
    if environ.get(ENV_DATA):
        return Path(environ[ENV_DATA])
    config = Path(run_dir) / ".hydra" / "config.yaml"
    if not config.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        root = Path(str(OmegaConf.select(OmegaConf.load(config), "data.root", throw_on_resolution_failure=True)))
    except Exception:  # noqa: BLE001  (an interpolation this process cannot resolve: no dataset found)
        return None
    for candidate in (root, REPO / root):
        if (candidate / "trav_maps").is_dir():
            return candidate
    return None


def episode_paths(run: Run, out_dir: str | Path, count: int = 4, root: str | Path | None = None) -> Path:
    """The first ``count`` episodes of ``run`` over their floor plans as ``out_dir/paths_<method>.png``: drawn
    anew from the dataset at ``root`` (default ``dataset_root``), else the run's own ``plots/episodes.png``."""
    out_dir = Path(out_dir)
    root = Path(root) if root is not None else dataset_root(run.path)
    if root is not None:
        from flona.data.reader import FloNaDataset
        from flona.evaluation.benchmark import load_benchmark
        from flona.evaluation.plots import plot_episodes
        from flona.evaluation.results import completed_episodes

        bench = load_benchmark(FloNaDataset(root), "test")
        done = completed_episodes(run.path)
        specs = [e for e in bench.episodes if e.key in done][:count]
        if specs:
            return plot_episodes(run.path, specs, bench.scenes, out_dir / f"paths_{run.method}.png")
    copied = copy_path_plots({run.method: run.path}, out_dir)
    if run.method not in copied:
        raise FileNotFoundError(f"{run.path}: no plots/episodes.png, and its dataset was not found (set {ENV_DATA})")
    return copied[run.method]


def _finite(d: Estimate) -> Estimate:
    """A paired difference for ``errorbar``: no bar where it has no interval (fewer than two scenes)."""
    if math.isnan(d.low) or math.isnan(d.high):
        return Estimate(d.value, d.value, d.value)
    return Estimate(d.value, d.low, d.high)


def paired_comparison(a: Run, b: Run, out: str | Path, tau_d: str = "0.3") -> tuple[Path, list[PairedCell]]:
    """``compare_runs(a, b)`` at ``tau_d`` for every tau_c: left, the differences A - B in SR and SPL (points)
    with their paired bootstrap intervals; right, the pairs won by each alone, with McNemar's exact p.
    Returns the PNG and the cells of every (tau_d, tau_c)."""
    cells = compare_runs(a.path, b.path)
    row = [c for c in cells if c.tau_d == tau_d]
    if not row:
        raise ValueError(f"no tau_d = {tau_d} in the comparison of {a.name} and {b.name}")
    name_a, name_b = _labels([a, b])
    xs = list(range(len(row)))
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2))
    for k, (attr, label) in enumerate((("sr", "SR"), ("spl", "SPL"))):
        errorbar(left, [x + (k - 0.5) * 0.1 for x in xs], [_finite(getattr(c, attr)) for c in row], label=label,
                  color=f"C{k}")
    left.axhline(0, color="k", lw=0.8)
    left.set_xticks(xs, [c.tau_c for c in row])
    left.set(xlabel="collision budget tau_c", ylabel=f"{name_a} - {name_b}, points (95 % paired)",
             title=f"differences at tau_d = {tau_d} m")
    left.legend(fontsize=8)
    left.grid(alpha=0.3)
    right.bar([x - 0.2 for x in xs], [c.wins_a for c in row], 0.4, label=f"won by {name_a} only")
    right.bar([x + 0.2 for x in xs], [c.wins_b for c in row], 0.4, label=f"won by {name_b} only")
    for x, c in zip(xs, row):
        right.annotate(f"p={c.p_value:.2g}", (x, max(c.wins_a, c.wins_b)), ha="center", va="bottom", fontsize=7)
    right.set_xticks(xs, [c.tau_c for c in row])
    right.set(xlabel="collision budget tau_c", ylabel="pairs", title="pairs where the two differ (McNemar p)")
    right.legend(fontsize=8)
    right.grid(alpha=0.3, axis="y")
    save_figure(fig, Path(out))
    return Path(out), cells


def localizer_recall(run: Run, out: str | Path) -> Path:
    """The single-frame recall of the localizer evaluated in ``run`` against the distance threshold (network,
    oracle, random pose, F3Loc's published points)."""
    from flona.localization.report import plot_recall

    metrics = json.loads((run.path / LOCALIZATION).read_text(encoding="utf-8"))
    return plot_recall(metrics["recall_curve"], out)
