"""Two methods evaluated on the same episodes, compared pair by pair.

For every (tau_d, tau_c) cell: the pairs won by each (A succeeds where B fails, and the reverse), McNemar's
exact test on those discordant pairs (two-sided binomial, p = 0.5), and paired bootstrap intervals of the
differences A - B in SR, SPL (percentage points) and collisions per episode (counted up to where the walk
stopped), drawing the scenes with replacement so that episodes of one scene stay together. Overlapping
intervals of two methods say little when they ran on the same episodes; the pairing says much more.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from flona.errors import ConfigError
from flona.evaluation.metrics import (Estimate, MetricsConfig, cluster_bootstrap, episode_outcomes,
                                      percentile_interval)
from flona.evaluation.results import METRICS, SUBSETS, completed_episodes, grid_key, load_results, spl_lengths

SIGNIFICANCE = 0.05  # a paired ordering holds (or does not) below this p


@dataclass(frozen=True)
class PairedCell:
    """The comparison at one (tau_d, tau_c) cell; SR and SPL in percent; the differences A - B (means over the
    pairs with their 95 % paired bootstrap intervals) in points, collisions per episode."""

    tau_d: str
    tau_c: str
    sr_a: float
    sr_b: float
    wins_a: int  # pairs A succeeded in and B failed
    wins_b: int
    p_value: float  # McNemar's exact test
    sr: Estimate
    spl: Estimate
    collisions: Estimate  # per episode

    def verdict(self) -> str:
        """Whether A > B in SR by the paired test: ``holds``, ``does not hold`` or ``undecided``."""
        if self.p_value < SIGNIFICANCE and self.wins_a != self.wins_b:
            return "holds" if self.wins_a > self.wins_b else "does not hold"
        return "undecided"


def mcnemar_exact(wins_a: int, wins_b: int) -> float:
    """Two-sided exact McNemar p of ``wins_a`` against ``wins_b`` discordant pairs (1 when there are none)."""
    n = wins_a + wins_b
    return 1.0 if n == 0 else float(binomtest(wins_a, n, 0.5).pvalue)


def interval_verdict(d: Estimate, higher_is_better: bool = True) -> str:
    """A better than B by a paired interval of A - B: entirely on the better side of 0 holds, entirely on the
    other side does not, across 0 (or no interval) undecided."""
    better, worse = (d.low > 0, d.high < 0) if higher_is_better else (d.high < 0, d.low > 0)
    return "holds" if better else "does not hold" if worse else "undecided"


def _scoring(run_dir: Path) -> MetricsConfig:
    path = Path(run_dir) / METRICS
    record = json.loads(path.read_text(encoding="utf-8")).get("metrics_config", {}) if path.is_file() else {}
    return MetricsConfig(**record)


def _outcomes(run_dir: Path, keys: list, config: MetricsConfig) -> tuple[list[dict], np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """(records, success, spl, collisions), each array (N, n_d, n_c), of the episodes ``keys``."""
    done = load_results(run_dir, keys)
    records = [r for r, _ in done]
    lengths = spl_lengths(records, config.spl_length, run_dir)
    out = [episode_outcomes(s, r["goal"], l, config.tau_d, config.tau_c, config.collision_rule,
                            config.collision_unit) for (r, s), l in zip(done, lengths)]
    return records, *(np.stack([getattr(o, k) for o in out]).astype(np.float64)
                      for k in ("success", "spl", "collisions"))


def _first_mismatch(a: list[dict], b: list[dict], run_a: Path, run_b: Path) -> str | None:
    keys_a, keys_b = [(r["scene"], r["traj"]) for r in a], [(r["scene"], r["traj"]) for r in b]
    for key in sorted(set(keys_a) ^ set(keys_b)):
        where = run_a if key in set(keys_a) else run_b
        return f"episode {key[0]} traj {key[1]} is in {where} only"
    other = {(r["scene"], r["traj"]): r for r in b}
    for r in a:
        o = other[(r["scene"], r["traj"])]
        for field in ("start", "goal"):
            if not np.allclose(r[field], o[field]):
                return f"episode {r['scene']} traj {r['traj']} has {field} {r[field]} in {run_a}, {o[field]} in {run_b}"
    return None


def compare_runs(run_a: str | Path, run_b: str | Path, config: MetricsConfig | None = None,
                 subset: str | None = None) -> list[PairedCell]:
    """Every (tau_d, tau_c) cell of A against B, scored by ``config`` (default: as A's metrics.json records,
    which must match B's), on all episodes or on a ``subset`` (``results.SUBSETS``: route_blocked, route_clear).
    Refuses runs whose episodes differ, naming the first mismatch."""
    run_a, run_b = Path(run_a), Path(run_b)
    if config is None:
        config = _scoring(run_a)
        if _scoring(run_b) != config:
            raise ConfigError(f"{run_a} and {run_b} were scored differently (metrics_config in their {METRICS}); "
                              "recompute one of them with the other's metrics settings")
    records_a = [r for r, _ in load_results(run_a)]
    records_b = [r for r, _ in load_results(run_b)]
    if not records_a:
        raise ConfigError(f"no episodes in {run_a} (episodes.jsonl)")
    mismatch = _first_mismatch(records_a, records_b, run_a, run_b)
    if mismatch:
        raise ConfigError(f"{run_a} and {run_b} did not run the same episodes, so they cannot be paired: {mismatch}")
    if subset is not None:
        if subset not in SUBSETS:
            raise ConfigError(f"subset must be one of {list(SUBSETS)}, got {subset!r}")
        if any(r.get("route_blocked") is None for r in records_a):
            raise ConfigError(f"the episodes of {run_a} do not say whether their route is blocked (route_blocked): "
                              "evaluate again to compare subsets")
        records_a = [r for r in records_a if r["route_blocked"] == SUBSETS[subset]]
        if not records_a:
            raise ConfigError(f"no {subset} episodes in {run_a}")
    keys = sorted((r["scene"], r["traj"]) for r in records_a)
    _, sa, pa, ca = _outcomes(run_a, keys, config)
    _, sb, pb, cb = _outcomes(run_b, keys, config)
    scenes = [k[0] for k in keys]

    def difference(a: np.ndarray, b: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
        diff = scale * (a - b)
        if len(set(scenes)) < 2 or not config.bootstrap_samples:
            return diff.mean(0), np.full((*diff.shape[1:], 2), np.nan)
        boot = cluster_bootstrap(diff, scenes, config.bootstrap_samples, config.bootstrap_seed)
        return diff.mean(0), percentile_interval(boot)

    sr, spl, coll = difference(sa, sb, 100.0), difference(pa, pb, 100.0), difference(ca, cb, 1.0)
    wins_a = ((sa > 0.5) & (sb < 0.5)).sum(0)
    wins_b = ((sb > 0.5) & (sa < 0.5)).sum(0)
    cells = []
    for i, d in enumerate(config.tau_d):
        for j, c in enumerate(config.tau_c):
            diffs = [Estimate(float(v[0][i, j]), *(float(x) for x in v[1][i, j])) for v in (sr, spl, coll)]
            cells.append(PairedCell(grid_key(d), grid_key(c), float(100 * sa[:, i, j].mean()), float(100 * sb[:, i, j].mean()),
                                    int(wins_a[i, j]), int(wins_b[i, j]),
                                    mcnemar_exact(int(wins_a[i, j]), int(wins_b[i, j])), *diffs))
    return cells


def cell(cells: list[PairedCell], tau_d: str, tau_c: str) -> PairedCell:
    """The comparison at one cell (keys as in metrics.json: "0.3", "50", "inf")."""
    for c in cells:
        if c.tau_d == tau_d and c.tau_c == tau_c:
            return c
    raise ConfigError(f"no cell tau_d={tau_d}, tau_c={tau_c} in the comparison; it has tau_d "
                      f"{sorted({c.tau_d for c in cells})} and tau_c {sorted({c.tau_c for c in cells})}")


def comparison_table(cells: list[PairedCell], name_a: str = "A", name_b: str = "B") -> str:
    """Markdown: one row per cell."""
    head = ["tau_d", "tau_c", f"SR {name_a}", f"SR {name_b}", f"won by {name_a} only", f"won by {name_b} only",
            "McNemar p", "SR diff [95 %]", "SPL diff [95 %]", "collisions / episode diff [95 %]"]
    rows = [[c.tau_d, c.tau_c, f"{c.sr_a:.1f}", f"{c.sr_b:.1f}", str(c.wins_a), str(c.wins_b), f"{c.p_value:.3g}",
             c.sr.format(signed=True), c.spl.format(signed=True), c.collisions.format(2, signed=True)]
            for c in cells]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *("| " + " | ".join(r) + " |" for r in rows)]
    return "\n".join(lines) + "\n"


def headline(c: PairedCell, name_a: str = "A", name_b: str = "B") -> str:
    """One line: the paired comparison at a cell."""
    return (f"{name_a} vs {name_b} at tau_d = {c.tau_d} m, tau_c = {c.tau_c}: SR {c.sr_a:.1f} vs {c.sr_b:.1f} %, "
            f"pairs won {c.wins_a} / {c.wins_b}, McNemar p = {c.p_value:.3g}; differences {name_a} - {name_b}: "
            f"SR {c.sr.format(signed=True)} points, SPL {c.spl.format(signed=True)} points, collisions per episode "
            f"{c.collisions.format(2, signed=True)}")


LOCALIZATION_FRAMES = "localization_frames.csv"  # written by flona.localization.evaluation
LOCALIZATION_THRESHOLDS = (0.5, 1.0)  # metres


def _frame_errors(run_dir: Path) -> dict[tuple, dict[str, float]]:
    path = Path(run_dir) / LOCALIZATION_FRAMES
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err}") from err
    columns = lines[0].split(",") if lines else []
    if columns[:3] != ["scene", "trajectory", "frame"]:
        raise ConfigError(f"{path} is not a localizer evaluation's frame table (header {columns[:3]})")
    rows = {}
    for line in lines[1:]:
        values = line.split(",")
        rows[tuple(values[:3])] = {c: float(v) for c, v in zip(columns[3:], values[3:]) if c.endswith("_error_m")}
    return rows


def compare_localizations(run_a: str | Path, run_b: str | Path) -> str:
    """Markdown: two localizer evaluations of the same frames (``localization_frames.csv``), frame by frame:
    for each estimate both hold (single frame, fused) and each threshold, the recall of each with its Wilson
    interval, the frames only A / only B localized within it, and McNemar's exact p."""
    from torch import tensor

    from flona.evaluation.metrics import wilson_interval

    a, b = _frame_errors(run_a), _frame_errors(run_b)
    if a.keys() != b.keys():
        only = sorted(a.keys() ^ b.keys())[:3]
        raise ConfigError(f"{run_a} and {run_b} evaluated different frames (e.g. {only}): evaluate both with the "
                          f"same split, frames_per_scene and seed")
    keys = sorted(a)
    if not keys:
        raise ConfigError(f"{run_a}/{LOCALIZATION_FRAMES} holds no frames")
    estimates = [c for c in a[keys[0]] if c in b[keys[0]]]  # single frame, oracle, fused, ... as both hold
    lines = [f"{len(keys)} frames; A = {run_a}, B = {run_b}", "",
             "| estimate | within | A % [95 %] | B % [95 %] | only A | only B | McNemar p |", "|---|---|---|---|---|---|---|"]
    for name in estimates:
        for limit in LOCALIZATION_THRESHOLDS:
            hit_a = np.array([a[k][name] < limit for k in keys])  # as flona.localization.metrics.recall
            hit_b = np.array([b[k][name] < limit for k in keys])
            cells = []
            for hit in (hit_a, hit_b):
                low, high = wilson_interval(tensor(float(hit.sum())), tensor(float(len(hit)))).tolist()
                cells.append(f"{100 * hit.mean():.1f} [{low:.1f}, {high:.1f}]")
            wins_a, wins_b = int((hit_a & ~hit_b).sum()), int((hit_b & ~hit_a).sum())
            lines.append(f"| {name.removesuffix('_error_m')} | {limit:g} m | {cells[0]} | {cells[1]} | {wins_a} | "
                         f"{wins_b} | {mcnemar_exact(wins_a, wins_b):.2g} |")
    return "\n".join(lines) + "\n"


def ablation_table(full: str | Path, variants: list[tuple[str, str | Path]], tau_d: str = "0.3",
                   tau_cs: tuple[str, ...] = ("50", "0")) -> str:
    """Markdown: each variant (a name, e.g. the lever it turns off, and its run dir) against the ``full`` recipe
    on the same episodes: per tau_c of ``tau_cs`` its SR, the pairs won by the full recipe / by the variant and
    McNemar's p; the paired collision difference per episode (variant - full) at the first tau_c. A lever earns
    its place where the full recipe wins significantly more pairs than the variant without it."""
    if not variants:
        raise ConfigError("an ablation needs at least one variant run beside the full recipe's")
    compared = [(name, [cell(compare_runs(full, run), tau_d, c) for c in tau_cs]) for name, run in variants]
    head = ["variant", *(h for c in tau_cs for h in (f"SR % (tau_c {c})", "pairs full / variant", "McNemar p")),
            f"collisions / episode, variant - full [95 %] (tau_c {tau_cs[0]})"]
    rows = [["full recipe", *(x for p in compared[0][1] for x in (f"{p.sr_a:.1f}", "", "")), ""]]
    for name, at in compared:
        d = at[0].collisions
        rows.append([name, *(x for p in at for x in (f"{p.sr_b:.1f}", f"{p.wins_a} / {p.wins_b}", f"{p.p_value:.2g}")),
                     Estimate(-d.value, -d.high, -d.low).format(2, signed=True)])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *("| " + " | ".join(r) + " |" for r in rows)]
    episodes = len(completed_episodes(full))
    return (f"Each variant against the full recipe ({full}), {episodes} episodes paired, tau_d = {tau_d} m\n\n"
            + "\n".join(lines) + "\n")
