"""``python -m flona.report DIR [DIR ...]``: gather evaluation runs (or a whole multirun) into one table;
``python -m flona.report compare RUN_A RUN_B``: compare two runs of the same episodes pair by pair;
``python -m flona.report ablation FULL VARIANT [...]``: each variant paired against the full recipe, one row each.

Every ``metrics.json`` under the given folders becomes a row: the method, the overrides that set its run
apart (from Hydra's ``.hydra/overrides.yaml``, e.g. ``pose.noise_std=0.3`` of a pose-noise sweep), the
number of episodes, SR and SPL at one (tau_d, tau_c) cell (the paper's headline: 0.3 m, 50 collisions)
with their intervals (Wilson / normal, and by a bootstrap over the scenes) and the mean collisions of
successful episodes there. ``compare`` prints, for every (tau_d, tau_c) cell, the pairs won by each, McNemar's
exact p and paired bootstrap intervals of the SR, SPL and collision differences
(``flona.evaluation.comparison``); given two localizer evaluations (``+experiment=f3loc``) of the same frames it
compares them frame by frame (recall within 0.5 / 1 m, frames won by each, McNemar). ``--out FILE`` also writes
the Markdown.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

from flona.errors import ConfigError, DatasetError, entry_point
from flona.evaluation.results import SUBSETS, interval
from flona.io import atomic_write_text

COMMON = ("+experiment=", "ckpt_path=", "data.root=", "hydra.", "evaluation.progress", "pose.checkpoint=")


def _override_items(run_dir: Path) -> list[str]:
    """The Hydra overrides a run was made with (``.hydra/overrides.yaml``; none without one)."""
    path = run_dir / ".hydra" / "overrides.yaml"
    return (yaml.safe_load(path.read_text()) or []) if path.is_file() else []


def _overrides(run_dir: Path) -> str:
    return " ".join(o for o in _override_items(run_dir) if not o.startswith(COMMON))


def gather(dirs: list[Path], tau_d: str = "0.3", tau_c: str = "50") -> list[dict]:
    rows = []
    for d in dirs:
        for path in sorted(Path(d).rglob("metrics.json")):
            try:
                m = json.loads(path.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise DatasetError(f"unreadable {path} ({exc}): rerun that evaluation or leave it out") from None
            if tau_d not in m.get("sr", {}) or tau_c not in m["sr"][tau_d]:
                raise ConfigError(f"{path}: no SR at tau_d={tau_d}, tau_c={tau_c} (--tau-d, --tau-c)")
            rows.append({"run": str(path.parent), "method": m["method"], "settings": _overrides(path.parent),
                         "grid": {c: (m["sr"][tau_d][c], m["spl"][tau_d][c]) for c in m["sr"][tau_d]},
                         "episodes": m["episodes"], "sr": m["sr"][tau_d][tau_c], "spl": m["spl"][tau_d][tau_c],
                         "collisions": m["mean_collisions"].get(tau_c),
                         **{k: m.get(k, {}).get(tau_d, {}).get(tau_c)
                            for k in ("sr_ci", "spl_ci", "sr_ci_scene", "spl_ci_scene")}})
    return rows


def _with_interval(value: float, ci: list[float] | None) -> str:
    return f"{value:.1f}" if ci is None else f"{value:.1f} [{ci[0]:.1f}, {ci[1]:.1f}]"


def table(rows: list[dict], tau_d: str, tau_c: str) -> str:
    lines = ["| method | settings | episodes | SR % [95 % CI] | by scene | SPL % [95 % CI] | by scene | collisions |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        coll = "-" if r["collisions"] is None else f"{r['collisions']:.2f}"
        lines.append(f"| {r['method']} | {r['settings'] or '-'} | {r['episodes']} | "
                     f"{_with_interval(r['sr'], r['sr_ci'])} | {interval(r['sr_ci_scene'])} | "
                     f"{_with_interval(r['spl'], r['spl_ci'])} | {interval(r['spl_ci_scene'])} | {coll} |")
    return (f"SR and SPL at tau_d = {tau_d} m, tau_c = {tau_c} (95 % intervals: Wilson / normal, and by a bootstrap "
            "over the scenes); collisions: mean of successful episodes\n\n" + "\n".join(lines) + "\n")


def grid_table(rows: list[dict], tau_d: str) -> str:
    """Methods side by side: SR / SPL (%) at ``tau_d`` for every tau_c."""
    names = [f"{r['method']} {r['settings']}".strip() for r in rows]
    cs = list(rows[0]["grid"])
    lines = ["| tau_c | " + " | ".join(names) + " |", "|---|" + "---|" * len(rows)]
    for c in cs:
        cells = [f"{r['grid'][c][0]:.1f} / {r['grid'][c][1]:.1f}" if c in r["grid"] else "-" for r in rows]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return f"SR / SPL (%) at tau_d = {tau_d} m for each collision budget tau_c\n\n" + "\n".join(lines) + "\n"


def compare_main(argv: list[str]) -> int:
    from flona.evaluation.comparison import (LOCALIZATION_FRAMES, cell, compare_localizations, compare_runs,
                                             comparison_table, headline)

    parser = argparse.ArgumentParser(prog="python -m flona.report compare",
                                     description="compare two evaluation runs of the same episodes, pair by pair")
    parser.add_argument("run_a", type=Path, help="evaluation run dir of method A")
    parser.add_argument("run_b", type=Path, help="evaluation run dir of method B (the reference)")
    parser.add_argument("--tau-d", default="0.3", help="the headline cell's goal radius")
    parser.add_argument("--tau-c", default="50", help="the headline cell's collision budget")
    parser.add_argument("--out", type=Path, default=None, help="also write the Markdown here")
    args = parser.parse_args(argv)
    for d in (args.run_a, args.run_b):
        if not d.is_dir():
            raise ConfigError(f"not a directory: {d} (give two evaluation run dirs)")
    if all((d / LOCALIZATION_FRAMES).is_file() for d in (args.run_a, args.run_b)):  # two localizer evaluations
        text = compare_localizations(args.run_a, args.run_b)
        if args.out:
            atomic_write_text(args.out, text)
        print(text)
        return 0
    cells = compare_runs(args.run_a, args.run_b)
    a, b = (_name(d) for d in (args.run_a, args.run_b))
    subsets = ""
    if all(r.get("route_blocked") is not None for r in _records(args.run_a)):
        subsets = "".join(f"- {name}: " + headline(cell(compare_runs(args.run_a, args.run_b, subset=name),
                                                        args.tau_d, args.tau_c), a, b) + "\n" for name in SUBSETS)
        subsets = "\nOn the episodes whose floor-plan route runs into furniture and on the others:\n" + subsets
    text = (headline(cell(cells, args.tau_d, args.tau_c), a, b) + "\n" + subsets + "\n"
            + f"A = {a} ({args.run_a}), B = {b} ({args.run_b}); differences A - B, 95 % paired bootstrap over the "
            "scenes\n\n" + comparison_table(cells, "A", "B"))
    if args.out:
        atomic_write_text(args.out, text)
    print(text)
    return 0


def _setting_difference(run: Path, full: Path) -> str:
    """What sets ``run`` apart from ``full``: its Hydra overrides that ``full`` lacks, and ``without`` those of
    ``full`` it lacks (the checkpoint included: a lever of training shows as another ``ckpt_path``)."""
    mine, theirs = ([o for o in _override_items(d) if not o.startswith(("hydra.", "evaluation.progress"))]
                    for d in (run, full))
    text = " ".join([o for o in mine if o not in theirs] + [f"without {o}" for o in theirs if o not in mine])
    return text or run.name


def ablation_main(argv: list[str]) -> int:
    from flona.evaluation.comparison import ablation_table

    parser = argparse.ArgumentParser(prog="python -m flona.report ablation",
                                     description="variants of a recipe, each paired against the full recipe")
    parser.add_argument("full", type=Path, help="evaluation run dir of the full recipe")
    parser.add_argument("variants", nargs="+", help="evaluation run dirs of the variants (same episodes), each "
                        "RUN or LABEL=RUN (unlabelled rows are named by the overrides that set them apart)")
    parser.add_argument("--tau-d", default="0.3")
    parser.add_argument("--tau-c", nargs="+", default=["50", "0"], help="collision budgets, one column group each")
    parser.add_argument("--out", type=Path, default=None, help="also write the Markdown here")
    args = parser.parse_args(argv)
    variants = []
    for item in args.variants:
        label, _, run = item.partition("=") if "=" in item and not Path(item).is_dir() else ("", "", item)
        variants.append((label, Path(run)))
    missing = [d for d in (args.full, *(run for _, run in variants)) if not d.is_dir()]
    if missing:
        raise ConfigError(f"not a directory: {', '.join(map(str, missing))} (give evaluation run dirs)")
    text = ablation_table(args.full, [(label or _setting_difference(run, args.full), run) for label, run in variants],
                          args.tau_d, tuple(args.tau_c))
    if args.out:
        atomic_write_text(args.out, text)
    print(text)
    return 0


def _records(run_dir: Path) -> list[dict]:
    from flona.evaluation.results import completed_episodes

    return list(completed_episodes(run_dir).values())


def _name(run_dir: Path) -> str:
    """The method recorded in a run's metrics.json, else the run dir's name."""
    try:
        return json.loads((run_dir / "metrics.json").read_text())["method"] or run_dir.name
    except (OSError, ValueError, KeyError):
        return run_dir.name


@entry_point
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["compare"]:
        return compare_main(argv[1:])
    if argv[:1] == ["ablation"]:
        return ablation_main(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m flona.report", description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", type=Path, help="evaluation run dirs or multirun dirs")
    parser.add_argument("--tau-d", default="0.3")
    parser.add_argument("--tau-c", default="50")
    parser.add_argument("--out", type=Path, default=None, help="also write the Markdown table here")
    args = parser.parse_args(argv)
    missing = [d for d in args.dirs if not d.is_dir()]
    if missing:
        raise ConfigError(f"not a directory: {', '.join(map(str, missing))}")
    rows = gather(args.dirs, args.tau_d, args.tau_c)
    if not rows:
        raise ConfigError(f"no metrics.json under {', '.join(map(str, args.dirs))}: give evaluation run dirs "
                          "(python -m flona.evaluate writes them) or a multirun dir holding them")
    text = table(rows, args.tau_d, args.tau_c) + "\n" + grid_table(rows, args.tau_d)
    if args.out:
        atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
