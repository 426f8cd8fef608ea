"""The report's figures (PNG, matplotlib Agg): SR against tau_c per method, SR against pose noise, and the
agent paths over the floor plans that every evaluation draws (``plots/episodes.png``)."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

from flona.io import atomic_write_bytes  # noqa: E402
from flona.study.tables import NAMES, PAPER_TABLE3, TABLE1, estimate, noise_keys  # noqa: E402


def save_figure(fig: plt.Figure, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def errorbar(ax: plt.Axes, xs: list[float], estimates: list, **kwargs) -> None:
    values = [e.value for e in estimates]
    ax.errorbar(xs, values, yerr=[[e.value - e.low for e in estimates], [e.high - e.value for e in estimates]],
                marker="o", capsize=3, **kwargs)


def sr_against_tau_c(results: dict, tau_d: str, path: Path) -> Path:
    """SR (%) with 95 % intervals against the collision budget, one line per method."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    cs = [str(c) for c in results[TABLE1[0]]["mean_collisions"]]
    for i, m in enumerate([*TABLE1, "loc_diff"]):
        offset = (i - 3) * 0.05  # side by side, so the intervals stay readable
        errorbar(ax, [j + offset for j in range(len(cs))], [estimate(results[m], "sr", tau_d, c) for c in cs],
                  label=NAMES[m])
    ax.set_xticks(range(len(cs)), cs)
    ax.set(xlabel="collision budget tau_c", ylabel=f"SR % at tau_d = {tau_d} m", ylim=(0, 100))
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save_figure(fig, path)
    return path


def sr_against_noise(results: dict, tau_d: str, tau_c: str, path: Path) -> Path:
    """Loc-FloDiff(GT)'s SR against the pose noise (and the noise-trained policy's, if any), next to the paper's
    and to Naive-FloDiff's interval."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    levels = noise_keys(results)
    errorbar(ax, [s for s, _ in levels], [estimate(results[k], "sr", tau_d, tau_c) for _, k in levels],
              label="Loc-FloDiff(GT), here")
    trained = noise_keys(results, trained=True)
    if trained:
        errorbar(ax, [s for s, _ in trained], [estimate(results[k], "sr", tau_d, tau_c) for _, k in trained],
                  label="the same, trained with pose noise")
    paper = sorted(PAPER_TABLE3.items())
    ax.plot([s for s, _ in paper], [v[0] for _, v in paper], "*--", color="tab:gray", label="paper")
    naive = estimate(results["naive"], "sr", tau_d, tau_c)
    ax.axhspan(naive.low, naive.high, color="tab:red", alpha=0.15, label="Naive-FloDiff, here (95 %)")
    ax.set(xlabel="pose noise std (m)", ylabel=f"SR % at tau_d = {tau_d} m, tau_c = {tau_c}", ylim=(0, 100))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, path)
    return path


def copy_path_plots(run_dirs: dict[str, Path], out_dir: Path) -> dict[str, Path]:
    """Each method's ``plots/episodes.png`` (its first episodes over the floor plans) as ``paths_<method>.png``."""
    copied = {}
    for method, run_dir in run_dirs.items():
        src = run_dir / "plots" / "episodes.png"
        if src.is_file():
            dst = out_dir / f"paths_{method}.png"
            atomic_write_bytes(dst, src.read_bytes())
            copied[method] = dst
    return copied
