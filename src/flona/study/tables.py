"""The report's tables (the paper's Tables 1, 2, 3, A1, A2 beside its numbers) and the orderings it claims,
decided by paired tests on the episodes both methods ran (``flona.evaluation.comparison``).

``results``: method key (``flona.study.plan``) -> its ``metrics.json`` dict (DESIGN 1.4; SR, SPL in percent)
or, for ``localizer_*``, its ``localization_metrics.json`` dict. ``runs``: method key -> its evaluation run dir.
``heights``: the camera height (metres) of the world each localizer was trained on, ``{"base": 0.85, "high": 1.7}``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from flona.evaluation.comparison import PairedCell, cell, compare_runs, interval_verdict
from flona.evaluation.metrics import Estimate, wilson_interval

NAMES = {"loc_astar_f3": "Loc-A*(F3)", "loc_astar_gt": "Loc-A*(GT)", "naive": "Naive-FloDiff",
         "loc_f3": "Loc-FloDiff(F3)", "loc_gt": "Loc-FloDiff(GT)", "loc_diff": "Loc-Diff(GT)",
         "route_gt": "route follower (GT)", "loc_astar_gt_bump": "Loc-A*(GT) + bump memory"}
TABLE1 = ("loc_astar_f3", "loc_astar_gt", "loc_astar_gt_bump", "naive", "loc_f3", "route_gt", "loc_gt")
# The paper's numbers (FACTS 1): SR, SPL (%) at tau_d = 0.3 m, tau_c = 50.
PAPER_TABLE1 = {"loc_astar_f3": (0.6, 0.60), "loc_astar_gt": (29.4, 29.3), "naive": (15.6, 7.31),
                "loc_f3": (20.6, 9.98), "loc_gt": (68.4, 53.4)}
PAPER_TABLE2 = {"loc_astar_gt": {"10": 6.03, "30": 16.21, "50": 25.65},
                "loc_gt": {"10": 6.44, "30": 15.57, "50": 22.45}}
PAPER_TABLE3 = {0.0: (68.4, 53.4), 0.1: (26.0, 10.8), 0.3: (20.0, 8.21), 0.5: (24.0, 12.2)}
PAPER_A1 = {"base": 21.8, "high": 20.6}   # SR of Loc-FloDiff with F3* (the agent's height) / off-the-shelf F3Loc
PAPER_A2 = {"loc_diff": {"50": 63.0, "inf": 51.1}, "loc_gt": {"50": 68.4, "inf": 75.8}}
RULE = ("Both methods of an ordering A > B ran the same episodes, so it is decided pair by pair: in SR it **holds** "
        "when A wins more of the pairs where the two differ and McNemar's exact test gives p < 0.05, **does not "
        "hold** when B wins more with p < 0.05, and is **undecided** otherwise; in SPL it holds (does not hold) when "
        "the 95 % paired bootstrap interval of A - B, drawn by scene, lies above (below) 0. Localizer recall (not "
        "paired here) is decided by its Wilson intervals over the evaluated frames: A's entirely above B's holds.")


def estimate(metrics: dict, name: str, tau_d: str, tau_c: str) -> Estimate:
    """SR or SPL (``name``) at one cell of a metrics.json dict."""
    low, high = metrics[f"{name}_ci"][tau_d][tau_c]
    return Estimate(metrics[name][tau_d][tau_c], low, high)


def recall_estimate(localization: dict, key: str = "recall_1m") -> Estimate:
    """Single-frame recall (%) of a localization_metrics.json dict with its Wilson interval over the frames."""
    n = int(localization["frames"])
    value = float(localization["single_frame"][key])
    low, high = wilson_interval(torch.tensor([round(value * n / 100.0)], dtype=torch.float64),
                                torch.tensor([n], dtype=torch.float64))[0].tolist()
    return Estimate(value, low, high)


def verdict(a: Estimate, b: Estimate) -> str:
    """Whether A > B by the intervals (``RULE``)."""
    if a.low > b.high:
        return "holds"
    if a.high < b.low:
        return "does not hold"
    return "undecided"


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(head: list[str], rows: list[list[str]]) -> str:
    return "\n".join([_row(head), "|" + "---|" * len(head), *map(_row, rows)]) + "\n"


def table1(results: dict) -> str:
    """SR and SPL (%) with 95 % intervals for every tau_d x tau_c, one table per metric and tau_d."""
    first = results[TABLE1[0]]
    cs = [str(c) for c in first["mean_collisions"]]
    parts = []
    for name, label, column in (("sr", "SR", 0), ("spl", "SPL", 1)):
        for d in first[name]:
            head = ["method", *[f"tau_c {c}" for c in cs], "paper (tau_d 0.3, tau_c 50)"]
            rows = [[NAMES[m], *[str(estimate(results[m], name, d, c)) for c in cs],
                     f"{PAPER_TABLE1[m][column]:g}" if m in PAPER_TABLE1 else "-"] for m in TABLE1 if m in results]
            parts.append(f"{label} % [95 % interval] at tau_d = {d} m\n\n" + _table(head, rows))
    return "\n".join(parts)


def table2(results: dict) -> str:
    """Mean collisions of successful episodes per method and tau_c, with their intervals (bootstrap by scene)."""
    first = results[TABLE1[0]]
    cs = [c for c in first["mean_collisions"]]
    head = ["method", *[f"tau_c {c}" for c in cs], "paper (tau_c 10 / 30 / 50)"]
    rows = []
    for m in (m for m in TABLE1 if m in results):
        mc, ci = results[m]["mean_collisions"], results[m]["mean_collisions_ci"]
        paper = " / ".join(f"{v:g}" for v in PAPER_TABLE2[m].values()) if m in PAPER_TABLE2 else "-"
        rows.append([NAMES[m], *["-" if mc[c] is None else f"{mc[c]:.2f}" + ("" if ci[c] is None else
                                                                          f" [{ci[c][0]:.2f}, {ci[c][1]:.2f}]")
                                 for c in cs], paper])
    tau_d = first.get("mean_collisions_tau_d", 0.3)
    return (f"Mean collisions of successful episodes (tau_d = {tau_d:g} m; '-': no success), 95 % intervals by a "
            "bootstrap over the scenes. The paper's claim that Loc-FloDiff(GT) collides less than Loc-A*(GT) is "
            "decided pair by pair in the orderings below (collisions per episode).\n\n" + _table(head, rows))


def noise_keys(results: dict, trained: bool = False) -> list[tuple[float, str]]:
    """(noise std in metres, method key) of Table 3: the policy trained on true poses (the noise-free
    Loc-FloDiff(GT) first) or, with ``trained``, the one trained with pose noise (empty when there is none)."""
    if trained:
        return sorted((float(k.split("_", 1)[1]), k) for k in results if k.startswith("noisetrained_"))
    noisy = sorted((float(k.split("_", 1)[1]), k) for k in results if k.startswith("noise_"))
    return [(0.0, "loc_gt"), *noisy]


def table3(results: dict, headline: dict, train_noise: float | None = None) -> str:
    """SR and SPL against the pose noise of the rollouts, for the policy trained on true poses and, when the
    study trains one (``train_noise`` metres, ``data.pose_noise_std``), for the policy trained with pose noise."""
    d, c = headline["tau_d"], headline["tau_c"]
    trained = dict(noise_keys(results, trained=True))
    head = ["pose noise std (m)", "SR", "SPL"]
    if trained:
        head += [f"SR, trained with {train_noise:g} m", f"SPL, trained with {train_noise:g} m"]
    rows = []
    for std, key in noise_keys(results):
        paper = PAPER_TABLE3.get(std)
        row = [f"{std:g}", str(estimate(results[key], "sr", d, c)), str(estimate(results[key], "spl", d, c))]
        if trained:
            other = trained.get(std)
            row += ["-", "-"] if other is None else [str(estimate(results[other], m, d, c)) for m in ("sr", "spl")]
        rows.append(row + ["-" if paper is None else f"{paper[0]:g} / {paper[1]:g}"])
    naive = results["naive"]
    rows.append(["Naive-FloDiff (reference)", str(estimate(naive, "sr", d, c)), str(estimate(naive, "spl", d, c)),
                 *(["", ""] if trained else []), f"{PAPER_TABLE1['naive'][0]:g} / {PAPER_TABLE1['naive'][1]:g}"])
    trained_note = (f"; the last two columns: the same recipe trained with {train_noise:g} m of pose noise on its input "
                    "poses (`data.pose_noise_std`)" if trained else "; no policy trained with pose noise "
                    "(`study.train_pose_noise: null`)")
    return (f"Loc-FloDiff(GT) driven with Gaussian pose noise; SR and SPL % [95 % interval] at tau_d = {d} m, "
            f"tau_c = {c}, trained on true poses{trained_note}.\n\n"
            + _table([*head, "paper SR / SPL"], rows))


def tableA1(results: dict, headline: dict, heights: dict) -> str:
    d, c = headline["tau_d"], headline["tau_c"]
    rows = []
    for h, nav in (("base", "loc_f3"), ("high", "loc_f3_high")):
        loc = results[f"localizer_{h}"]
        rows.append([f"trained at {heights[h]:.2f} m", str(recall_estimate(loc)), f"{loc['sequential']['final']:.1f}",
                     str(estimate(results[nav], "sr", d, c)), str(estimate(results[nav], "spl", d, c)),
                     f"{PAPER_A1[h]:g}"])
    return (f"Both localizers tested on the {heights['base']:.2f} m world's test scenes: single-frame recall at 1 m, "
            "sequential "
            f"success at 1 m after the last filter step, and Loc-FloDiff driven by each (SR, SPL % at tau_d = {d} m, "
            f"tau_c = {c}). The paper: F3Loc retrained at the agent's height (F3*) vs off the shelf.\n\n"
            + _table(["localizer", "R@1 m % [95 %]", "sequential @1 m %", "SR", "SPL", "paper SR"], rows))


def tableA2(results: dict, headline: dict) -> str:
    d, c = headline["tau_d"], headline["tau_c"]
    rows = [[NAMES[m], str(estimate(results[m], "sr", d, c)), str(estimate(results[m], "sr", d, "inf")),
             str(estimate(results[m], "spl", d, c)), f"{PAPER_A2[m]['50']:g} / {PAPER_A2[m]['inf']:g}"]
            for m in ("loc_diff", "loc_gt")]
    return (f"SR and SPL % [95 % interval] at tau_d = {d} m\n\n"
            + _table(["method", f"SR tau_c {c}", "SR tau_c inf", f"SPL tau_c {c}", "paper SR tau_c 50 / inf"], rows))


@dataclasses.dataclass(frozen=True)
class Claim:
    """One of the paper's orderings A > B, the evidence and the verdict."""

    text: str
    a: str  # A's value (and interval)
    b: str
    evidence: str  # the paired test, or the intervals
    verdict: str


def _paired(text: str, c: PairedCell, metric: str) -> Claim:
    """A claim decided on one compared cell: SR by McNemar, SPL and collisions (fewer is better) by the paired
    interval of A - B."""
    if metric == "sr":
        return Claim(text, f"{c.sr_a:.1f}", f"{c.sr_b:.1f}", f"pairs won {c.wins_a} / {c.wins_b}, "
                     f"p = {c.p_value:.2g}; A - B {c.sr.format(signed=True)}", c.verdict())
    diff = c.spl if metric == "spl" else c.collisions
    unit = "points of SPL" if metric == "spl" else "collisions per episode"
    return Claim(text, "", "", f"A - B {diff.format(2 if metric == 'collisions' else 1, signed=True)} {unit}",
                 interval_verdict(diff, higher_is_better=metric == "spl"))


def orderings(results: dict, runs: dict[str, Path], headline: dict, heights: dict) -> list[Claim]:
    """Every ordering the paper claims, at the headline cell: navigation ones paired (``compare_runs`` of the two
    methods' run dirs), the localizers' recall by its intervals."""
    d, c = headline["tau_d"], headline["tau_c"]
    compared: dict[tuple[str, str], PairedCell] = {}

    def at(a: str, b: str) -> PairedCell:
        if (a, b) not in compared:
            compared[(a, b)] = cell(compare_runs(runs[a], runs[b]), d, c)
        return compared[(a, b)]

    low, high = f"{heights['base']:.2f} m localizer", f"{heights['high']:.2f} m localizer"
    claims = [_paired("Loc-FloDiff(GT) > Loc-A*(GT), SR", at("loc_gt", "loc_astar_gt"), "sr"),
              _paired("Loc-FloDiff(GT) > Loc-A*(GT), SPL", at("loc_gt", "loc_astar_gt"), "spl"),
              _paired("Loc-FloDiff(GT) collides less than Loc-A*(GT)", at("loc_gt", "loc_astar_gt"), "collisions"),
              _paired("Loc-FloDiff(GT) > Loc-Diff(GT), SR", at("loc_gt", "loc_diff"), "sr"),
              _paired("GT pose > localizer pose: Loc-FloDiff(GT) > Loc-FloDiff(F3), SR", at("loc_gt", "loc_f3"), "sr"),
              _paired("localizer pose > learned pose: Loc-FloDiff(F3) > Naive-FloDiff, SR", at("loc_f3", "naive"), "sr")]
    ra, rb = recall_estimate(results["localizer_base"]), recall_estimate(results["localizer_high"])
    claims.append(Claim(f"{low} > {high}, R@1 m", str(ra), str(rb), "Wilson intervals", verdict(ra, rb)))
    claims.append(_paired(f"{low} > {high}, SR of Loc-FloDiff(F3)", at("loc_f3", "loc_f3_high"), "sr"))
    levels = noise_keys(results)
    if len(levels) > 1:
        claims.append(_paired(f"SR falls with noise: no noise > {levels[-1][0]:g} m", at("loc_gt", levels[-1][1]),
                              "sr"))
        claims += [_paired(f"stays above Naive: {std:g} m noise > Naive-FloDiff, SR", at(k, "naive"), "sr")
                   for std, k in levels[1:]]
    return claims


def network_line(runs: dict[str, Path], headline: dict) -> str:
    """What the network adds to its route prior: Loc-FloDiff(GT) against the route follower, pair by pair."""
    from flona.evaluation.comparison import headline as paired_headline

    if "route_gt" not in runs:
        return ""
    c = cell(compare_runs(runs["loc_gt"], runs["route_gt"]), headline["tau_d"], headline["tau_c"])
    return paired_headline(c, "Loc-FloDiff(GT)", "the route follower") + ".\n"


def orderings_table(claims: list[Claim], headline: dict) -> str:
    rows = [[k.text, k.a, k.b, k.evidence, f"**{k.verdict}**"] for k in claims]
    return (f"{RULE} At tau_d = {headline['tau_d']} m, tau_c = {headline['tau_c']}.\n\n"
            + _table(["the paper's ordering A > B", "A", "B", "evidence", "here"], rows))
