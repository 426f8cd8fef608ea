"""The report's tables (the paper's Tables 1, 2, 3, A1, A2 beside its numbers) and the orderings it claims,
decided from the 95 % intervals.

``results``: method key (``flona.study.plan``) -> its ``metrics.json`` dict (DESIGN 1.4; SR, SPL in percent)
or, for ``localizer_*``, its ``localization_metrics.json`` dict. ``heights``: the camera height (metres) of the
world each localizer was trained on, ``{"base": 0.85, "high": 1.7}``.
"""

from __future__ import annotations

import dataclasses

import torch

from flona.evaluation.metrics import wilson_interval

NAMES = {"loc_astar_f3": "Loc-A*(F3)", "loc_astar_gt": "Loc-A*(GT)", "naive": "Naive-FloDiff",
         "loc_f3": "Loc-FloDiff(F3)", "loc_gt": "Loc-FloDiff(GT)", "loc_diff": "Loc-Diff(GT)"}
TABLE1 = ("loc_astar_f3", "loc_astar_gt", "naive", "loc_f3", "loc_gt")
# The paper's numbers (FACTS 1): SR, SPL (%) at tau_d = 0.3 m, tau_c = 50.
PAPER_TABLE1 = {"loc_astar_f3": (0.6, 0.60), "loc_astar_gt": (29.4, 29.3), "naive": (15.6, 7.31),
                "loc_f3": (20.6, 9.98), "loc_gt": (68.4, 53.4)}
PAPER_TABLE2 = {"loc_astar_gt": {"10": 6.03, "30": 16.21, "50": 25.65},
                "loc_gt": {"10": 6.44, "30": 15.57, "50": 22.45}}
PAPER_TABLE3 = {0.0: (68.4, 53.4), 0.1: (26.0, 10.8), 0.3: (20.0, 8.21), 0.5: (24.0, 12.2)}
PAPER_A1 = {"base": 21.8, "high": 20.6}   # SR of Loc-FloDiff with F3* (the agent's height) / off-the-shelf F3Loc
PAPER_A2 = {"loc_diff": {"50": 63.0, "inf": 51.1}, "loc_gt": {"50": 68.4, "inf": 75.8}}
RULE = ("An ordering A > B **holds** when A's 95 % interval lies entirely above B's, **does not hold** when it "
        "lies entirely below, and is **undecided** when the intervals overlap (SR: Wilson intervals; SPL: normal "
        "intervals; localizer recall: Wilson intervals over the evaluated frames).")


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A percentage and its 95 % interval [low, high]."""

    value: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.value:.1f} [{self.low:.1f}, {self.high:.1f}]"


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
            rows = [[NAMES[m], *[str(estimate(results[m], name, d, c)) for c in cs], f"{PAPER_TABLE1[m][column]:g}"]
                    for m in TABLE1]
            parts.append(f"{label} % [95 % interval] at tau_d = {d} m\n\n" + _table(head, rows))
    return "\n".join(parts)


def table2(results: dict) -> str:
    """Mean collisions of successful episodes per method and tau_c (no interval: metrics.json has none)."""
    first = results[TABLE1[0]]
    cs = [c for c in first["mean_collisions"]]
    head = ["method", *[f"tau_c {c}" for c in cs], "paper (tau_c 10 / 30 / 50)"]
    rows = []
    for m in TABLE1:
        mc = results[m]["mean_collisions"]
        paper = " / ".join(f"{v:g}" for v in PAPER_TABLE2[m].values()) if m in PAPER_TABLE2 else "-"
        rows.append([NAMES[m], *["-" if mc[c] is None else f"{mc[c]:.2f}" for c in cs], paper])
    tau_d = first.get("mean_collisions_tau_d", 0.3)
    return (f"Mean collisions of successful episodes (tau_d = {tau_d:g} m; '-': no success). metrics.json gives them "
            "no interval, so the paper's claim that Loc-FloDiff(GT) collides less than Loc-A*(GT) is not decided "
            "here.\n\n" + _table(head, rows))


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


def orderings(results: dict, headline: dict, heights: dict) -> list[tuple[str, Estimate, Estimate, str]]:
    """(claim, A, B, verdict) for every ordering the paper claims, at the headline cell."""
    d, c = headline["tau_d"], headline["tau_c"]

    def sr(m: str) -> Estimate:
        return estimate(results[m], "sr", d, c)

    low, high = f"{heights['base']:.2f} m localizer", f"{heights['high']:.2f} m localizer"
    claims = [("Loc-FloDiff(GT) > Loc-A*(GT), SR", sr("loc_gt"), sr("loc_astar_gt")),
              ("Loc-FloDiff(GT) > Loc-A*(GT), SPL", estimate(results["loc_gt"], "spl", d, c),
               estimate(results["loc_astar_gt"], "spl", d, c)),
              ("Loc-FloDiff(GT) > Loc-Diff(GT), SR", sr("loc_gt"), sr("loc_diff")),
              ("GT pose > localizer pose: Loc-FloDiff(GT) > Loc-FloDiff(F3), SR", sr("loc_gt"), sr("loc_f3")),
              ("localizer pose > learned pose: Loc-FloDiff(F3) > Naive-FloDiff, SR", sr("loc_f3"), sr("naive")),
              (f"{low} > {high}, R@1 m", recall_estimate(results["localizer_base"]),
               recall_estimate(results["localizer_high"])),
              (f"{low} > {high}, SR of Loc-FloDiff(F3)", sr("loc_f3"), sr("loc_f3_high"))]
    levels = noise_keys(results)
    if len(levels) > 1:
        claims.append((f"SR falls with noise: no noise > {levels[-1][0]:g} m", sr("loc_gt"), sr(levels[-1][1])))
        claims += [(f"stays above Naive: {std:g} m noise > Naive-FloDiff, SR", sr(k), sr("naive"))
                   for std, k in levels[1:]]
    return [(claim, a, b, verdict(a, b)) for claim, a, b in claims]


def orderings_table(claims: list[tuple[str, Estimate, Estimate, str]], headline: dict) -> str:
    rows = [[claim, str(a), str(b), f"**{v}**"] for claim, a, b, v in claims]
    return (f"{RULE} At tau_d = {headline['tau_d']} m, tau_c = {headline['tau_c']}.\n\n"
            + _table(["the paper's ordering A > B", "A", "B", "here"], rows))
