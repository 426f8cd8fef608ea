"""``python -m flona.study study=<smoke|quick|paper>``: every table of the paper from one command.

The study builds its two worlds (camera at 0.85 m and higher up), trains what the tables need (Loc-FloDiff,
Naive-FloDiff, Loc-Diff, a localizer per camera height) and evaluates every method, each stage one Hydra
multirun of ``flona.generate`` / ``flona.train`` / ``flona.evaluate`` jobs (``flona.study.jobs``), then writes
``report.md`` with the tables beside the paper's numbers, the orderings and the figures
(``flona.study.report``). Jobs live in ``<paths.output_dir>/study/<study.name>/jobs/<job>-<hash>``: a second
run of the same command, after an interruption anywhere, reuses every finished job and resumes the others.
"""

from flona.study.report import run_study

__all__ = ["run_study"]
