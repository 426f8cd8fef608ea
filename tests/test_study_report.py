"""The study report names its run dirs relative to the study's folder, never by a path of the machine."""

from flona.config import compose
from flona.study.plan import build_plan
from flona.study.report import STAGES_HEADING, stages_section


def test_stages_section_names_run_dirs_relative_to_the_study(tmp_path):
    study = tmp_path / "outputs" / "study" / "smoke"
    plan = build_plan(compose("study", ["study=smoke"]), study / "jobs")
    runs = [("worlds", 2, 2, 60.0), ("training", 6, 0, 1.0), ("evaluation", 16, 16, 600.0), ("report", 1, 1, 0.1)]
    text = stages_section(runs, {"worlds": 60.0, "training": 900.0}, plan)
    assert text.startswith(STAGES_HEADING)
    assert str(tmp_path) not in text and "/outputs" not in text
    assert "run dirs in `jobs/` and each stage's log in `logs/` of the study's folder, `study/smoke/`" in text
    jobs = [line for line in text.splitlines() if line.startswith("- ")]
    assert len(jobs) == 26 and all(line.startswith("- `jobs/") for line in jobs)
    assert "- `jobs/world_base-" in text and "| training | 6 | 0 | 6 | 0.0 | 15.0 |" in text
