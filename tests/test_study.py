"""``python -m flona.study``: the jobs of every preset compose, the ordering rule, bad input, the smoke study
end to end and its resumption after ``kill -9``."""

import re
import subprocess
import sys

import pytest
from hydra.errors import ConfigCompositionException

from flona.config import compose
from flona.errors import ConfigError
from flona.study import run_study
from flona.study.jobs import Job, StudyJobError, launch_stage, study_lock
from flona.study.plan import build_plan
from flona.study.report import STAGES_HEADING
from flona.study.tables import Estimate, verdict
from test_resume import kill_once

SECTIONS = ["## Table 1", "## Table 2", "## Table 3", "## Table A1", "## Table A2", "## The paper's orderings",
            "## Figures", STAGES_HEADING]


def study_overrides(tmp_path, data_dir, *extra):
    return ["study=smoke", f"paths.data_dir={data_dir}", f"paths.output_dir={tmp_path / 'outputs'}", *extra]


def comparable(report: str) -> str:
    """The report without its last section (stage times and job run dirs), the one part that differs between
    runs."""
    return report.split(STAGES_HEADING)[0]


@pytest.fixture(scope="module")
def smoke_study(tmp_path_factory):
    """(report dir, data dir) of one uninterrupted smoke study."""
    tmp = tmp_path_factory.mktemp("study")
    data = tmp_path_factory.mktemp("study_data")
    result = run_study(compose("study", [*study_overrides(tmp, data), f"run_dir={tmp / 'report'}"]))
    return result["report"].parent, data


def test_ordering_rule_reads_the_intervals():
    a, b = Estimate(60.0, 52.0, 68.0), Estimate(40.0, 32.0, 48.0)
    assert verdict(a, b) == "holds"
    assert verdict(b, a) == "does not hold"
    assert verdict(a, Estimate(50.0, 42.0, 58.0)) == "undecided"
    assert verdict(a, Estimate(52.0, 44.0, 52.0)) == "undecided"  # touching intervals decide nothing


@pytest.mark.parametrize("preset", ["smoke", "quick", "paper"])
def test_every_job_of_every_preset_composes(preset, tmp_path):
    for logger in ("csv", "all"):
        plan = build_plan(compose("study", [f"study={preset}", f"study.logger={logger}"]), tmp_path)
        jobs = [j for stage in plan.stages.values() for j in stage]
        assert len({j.key for j in jobs}) == len(jobs) == 26  # 2 worlds, 6 trainings, 18 evaluations
        for job in jobs:
            cfg = compose(job.entry, list(job.overrides))
            if logger == "all" and job.entry != "generate":
                assert cfg.logger.wandb.group == f"study_{preset}"


def test_bad_input_is_said_clearly(tmp_path):
    run = subprocess.run([sys.executable, "-m", "flona.study", "study=nope", f"hydra.run.dir={tmp_path}"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stderr.startswith("error:") and "nope" in run.stderr
    assert "Traceback" not in run.stderr
    with pytest.raises(ConfigCompositionException):
        compose("study", ["study.no_such_key=1"])
    with pytest.raises(ConfigError, match="study.launcher"):
        run_study(compose("study", ["study=smoke", "study.launcher=slurm", f"run_dir={tmp_path}"]))


def test_jobs_of_the_parallel_launcher_start_their_own_processes(tmp_path):
    """Jobs of ``local_parallel`` run in joblib's worker processes; the processes a job starts itself (here the
    generator's pool of 2) must start there as from the shell."""
    world = ["world=tiny", "world.scenes={small: 1, medium: 1, large: 0}", "world.episodes_per_scene={small: 1, "
             "medium: 1, large: 1}", "world.camera.resolution=32", "workers=2", "progress=false"]
    jobs = [Job(f"world_{i}", "generate", (*world, f"seed={i}", f"out_dir={tmp_path / str(i)}"),
                (str(tmp_path / str(i) / "trav_maps" / "floor_shapes.npy"),)) for i in range(2)]
    ran = launch_stage("worlds", jobs, tmp_path / "jobs", tmp_path / "logs", "local_parallel",
                       ["hydra.launcher.n_jobs=2"])
    assert ran == jobs and all(j.finished(tmp_path / "jobs") for j in jobs)


def test_a_second_run_of_a_running_study_is_refused(tmp_path):
    cfg = compose("study", study_overrides(tmp_path, tmp_path / "data", f"run_dir={tmp_path / 'report'}"))
    with study_lock(tmp_path / "outputs" / "study" / "smoke"):
        with pytest.raises(StudyJobError, match="running in another process"):
            run_study(cfg)


@pytest.mark.slow
def test_smoke_study_writes_every_table_and_figure(smoke_study):
    report_dir, _ = smoke_study
    report = (report_dir / "report.md").read_text()
    positions = [report.index(s) for s in SECTIONS]
    assert positions == sorted(positions)
    verdicts = re.findall(r"\| \*\*(holds|does not hold|undecided)\*\* \|$", report, re.MULTILINE)
    assert len(verdicts) == 12  # one row per ordering
    figures = ["sr_against_tau_c.png", "sr_against_noise.png",
               *[f"paths_{m}.png" for m in ("loc_astar_f3", "loc_astar_gt", "naive", "loc_f3", "loc_gt", "loc_diff")]]
    for name in figures:
        assert (report_dir / "figures" / name).stat().st_size > 1000 and f"(figures/{name})" in report


@pytest.mark.slow
def test_a_failed_job_is_named_with_its_run_dir_and_log(smoke_study, tmp_path):
    _, data = smoke_study  # its worlds: the study goes straight to the training that fails
    cfg = compose("study", study_overrides(tmp_path, data, "study.train.loc_gt=['trainer.no_such_key=1']",
                                           f"run_dir={tmp_path / 'report'}"))
    with pytest.raises(StudyJobError, match=r"study job train_loc_gt-\w+ did not finish.*run dir .*log .*training.log"):
        run_study(cfg)


@pytest.mark.slow
def test_study_killed_anywhere_continues_to_the_same_report(smoke_study, tmp_path):
    reference_dir, data = smoke_study
    cmd = [sys.executable, "-m", "flona.study", *study_overrides(tmp_path, data), f"hydra.run.dir={tmp_path / 'r'}"]
    jobs = tmp_path / "outputs" / "study" / "smoke" / "jobs"
    kill_once(cmd, tmp_path, lambda: any(jobs.glob("train_*/train_metrics.json")), timeout=240)
    finished = sorted(p.parent.name for p in jobs.glob("train_*/train_metrics.json"))
    assert 0 < len(finished) < 6 and not (tmp_path / "r" / "report.md").exists()
    kept = {p: p.stat().st_mtime_ns for name in finished for p in (jobs / name / "checkpoints").iterdir()}
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert f"stage training: {6 - len(finished)} of 6 jobs run" in run.stdout
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())  # the finished trainings were reused
    report = (tmp_path / "r" / "report.md").read_text()
    assert comparable(report) == comparable((reference_dir / "report.md").read_text())


def test_a_job_ends_its_wandb_run(monkeypatch):
    """A parallel launcher's worker runs several jobs: each must end its wandb run, or the next job logs into it."""
    import types

    from flona import config

    finished = []
    fake = types.SimpleNamespace(run=object(), finish=lambda: finished.append(True))
    monkeypatch.setitem(sys.modules, "wandb", fake)
    config._finish_wandb_run()
    assert finished == [True]
    fake.run = None  # no run open: nothing to end
    config._finish_wandb_run()
    assert finished == [True]
