"""Running a study stage by stage and writing its ``report.md`` (tables, orderings, figures, stage times)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from omegaconf import DictConfig

from flona.data.layout import WORLD_FILE
from flona.errors import ConfigError
from flona.io import atomic_write_json, atomic_write_text
from flona.runs import resolve_run_dir
from flona.study import figures, tables
from flona.study.jobs import launch_stage, study_lock
from flona.study.plan import STAGES, Plan, build_plan

LAUNCHERS = ("basic", "local_parallel", "cluster")
STAGES_HEADING = "## Stages and jobs"  # the last section: the only one that differs between runs of one study


def _check(cfg: DictConfig) -> None:
    s = cfg.study
    if s.launcher not in LAUNCHERS:
        raise ConfigError(f"study.launcher must be one of {list(LAUNCHERS)}, got {s.launcher!r}")
    if not s.noise_levels or any(float(v) <= 0 for v in s.noise_levels):
        raise ConfigError(f"study.noise_levels: give one or more noise stds > 0 (metres), got {list(s.noise_levels)}")
    if s.evaluate.episodes is not None and int(s.evaluate.episodes) < 1:
        raise ConfigError(f"study.evaluate.episodes must be >= 1 or null (all), got {s.evaluate.episodes}")


def _read(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def load_results(plan: Plan) -> dict:
    """Method key -> its metrics.json (or localization_metrics.json) dict."""
    return {m: _read(job.run_dir(plan.jobs_dir) / job.outputs[0]) for m, job in plan.methods.items()}


def run_study(cfg: DictConfig) -> dict:
    """Run every stage of ``cfg.study`` (reusing finished jobs) and write ``report.md`` into the run dir;
    returns ``{"report": path, "orderings": {claim: verdict}, "seconds": {stage: seconds of this run}}``."""
    _check(cfg)
    run_dir = resolve_run_dir(cfg)
    s = cfg.study
    work = Path(cfg.paths.output_dir).resolve() / "study" / str(s.name)
    plan = build_plan(cfg, work / "jobs")
    times_file = work / "stage_seconds.json"
    runs = []
    with study_lock(work):
        total = _read(times_file) if times_file.is_file() else {}
        for stage in STAGES:
            start = time.perf_counter()
            ran = launch_stage(stage, plan.stages[stage], plan.jobs_dir, work / "logs", str(s.launcher),
                               [str(o) for o in s.launcher_overrides])
            seconds = time.perf_counter() - start
            total[stage] = total.get(stage, 0.0) + seconds if ran else total.get(stage, 0.0)
            atomic_write_json(times_file, total)
            runs.append((stage, len(plan.stages[stage]), len(ran), seconds))
            print(f"study {s.name}: stage {stage}: {len(ran)} of {len(plan.stages[stage])} jobs run "
                  f"({seconds:.0f} s)")
    start = time.perf_counter()
    results = load_results(plan)
    headline = {"tau_d": str(s.headline.tau_d), "tau_c": str(s.headline.tau_c)}
    heights = camera_heights(cfg)
    run_dirs = {m: job.run_dir(plan.jobs_dir) for m, job in plan.methods.items()}
    claims = tables.orderings(results, run_dirs, headline, heights)
    text = report_text(cfg, plan, results, headline, heights, claims, run_dir)
    runs.append(("report", 1, 1, time.perf_counter() - start))
    text += stages_section(runs, total, plan)
    path = run_dir / "report.md"
    atomic_write_text(path, text)
    print(f"report: {path}")
    verdicts = {claim.text: claim.verdict for claim in claims}
    return {"report": path, "orderings": verdicts, "seconds": {stage: sec for stage, _, _, sec in runs}}


def camera_heights(cfg: DictConfig) -> dict[str, float]:
    """Camera height (metres) of the study's two worlds, as their ``world.json`` records it: ``{"base", "high"}``."""
    return {key: float(_read(Path(root) / WORLD_FILE)["world"]["camera"]["height"])
            for key, root in (("base", cfg.study.data_root), ("high", cfg.study.high_camera.data_root))}


def report_text(cfg: DictConfig, plan: Plan, results: dict, headline: dict, heights: dict[str, float],
                claims: list, run_dir: Path) -> str:
    """report.md up to the stages section (``claims``: ``tables.orderings``); draws the figures into
    ``run_dir/figures``."""
    s = cfg.study
    d = headline["tau_d"]
    run_dirs = {m: job.run_dir(plan.jobs_dir) for m, job in plan.methods.items()}
    fig_dir = run_dir / "figures"
    episodes = results["loc_gt"]["episodes"]
    tau_c_fig = figures.sr_against_tau_c(results, d, fig_dir / "sr_against_tau_c.png")
    noise_fig = figures.sr_against_noise(results, d, headline["tau_c"], fig_dir / "sr_against_noise.png")
    paths = figures.copy_path_plots({m: r for m, r in run_dirs.items() if m in (*tables.TABLE1, "loc_diff")},
                                    fig_dir)
    lines = [f"# The study `{s.name}`: the paper's tables on world `{s.world}`", "",
             f"{episodes} test episodes per method (seed {s.seed}), the same episodes for every method; 95 % intervals "
             "in brackets (SR: Wilson, SPL: normal; metrics.json also holds intervals by a bootstrap over the "
             "scenes). SPL divides by the geodesic shortest path, and an episode fails once its collisions exceed "
             "tau_c (the paper's definitions). The paper's numbers (FloNa, AAAI 2025) are for its benchmark "
             "(Gibson's test scenes), so compare orderings, not values.", "",
             "## Table 1: success rate and SPL", "", tables.table1(results),
             "What the network adds to the floor-plan route it is given (not one of the paper's orderings): "
             + tables.network_line(run_dirs, headline), "",
             "## Table 2: collisions", "", tables.table2(results),
             "## Table 3: pose noise", "", tables.table3(results, headline, s.train_pose_noise),
             "## Table A1: the localizer's camera height", "", tables.tableA1(results, headline, heights),
             "## Table A2: Loc-Diff vs Loc-FloDiff", "", tables.tableA2(results, headline),
             "## The paper's orderings", "", tables.orderings_table(claims, headline),
             "## Figures", "",
             f"![SR against tau_c](figures/{tau_c_fig.name})", "",
             f"![SR against pose noise](figures/{noise_fig.name})", ""]
    for m, p in paths.items():
        lines += [f"Agent paths over the floor plan, {tables.NAMES[m]} (its first episodes; expert and agent, "
                  f"collisions marked):", "", f"![{tables.NAMES[m]}](figures/{p.name})", ""]
    return "\n".join(lines) + "\n"


def stages_section(runs: list[tuple[str, int, int, float]], total: dict, plan: Plan) -> str:
    """The last section: per stage (name, jobs, jobs run now, seconds now) and the seconds summed over runs
    (``total``), then the jobs, by their run dirs relative to the study's folder (``plan.jobs_dir.parent``), so
    the report names no path of the machine it ran on."""
    rows = [f"| {stage} | {n} | {ran} | {n - ran if stage != 'report' else 0} | {sec / 60:.1f} | "
            f"{total.get(stage, sec) / 60:.1f} |" for stage, n, ran, sec in runs]
    study = plan.jobs_dir.parent
    jobs = [f"- `{job.run_dir(plan.jobs_dir).relative_to(study)}` ({job.entry})"
            for stage in STAGES for job in plan.stages[stage]]
    return "\n".join([STAGES_HEADING, "",
                      "| stage | jobs | run now | reused | minutes now | minutes, summed over the runs that ended "
                      "the stage |",
                      "|---|---|---|---|---|---|", *rows, "",
                      f"Jobs (run dirs in `{plan.jobs_dir.relative_to(study)}/` and each stage's log in `logs/` "
                      f"of the study's folder, `study/{study.name}/` in the output dir):",
                      "", *jobs]) + "\n"
