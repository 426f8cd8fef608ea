"""Study jobs: what one training, evaluation or world build is, where it lives, whether it finished, and running
a stage of them as one Hydra multirun (``hydra/sweeper=job_list``) with the study's launcher."""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import fcntl
import hashlib
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from flona.errors import FlonaError
from flona.io import atomic_write_json


class StudyJobError(FlonaError):
    """A job of the study did not finish; the message names it, its run dir and its log."""


@dataclasses.dataclass(frozen=True)
class Job:
    """One run of ``python -m flona.<entry> <overrides>``.

    ``outputs``: the files that exist once it has finished (each written atomically at its end), relative to
    the job's run dir or absolute (a world's files)."""

    label: str                      # what it is, e.g. train_loc_gt; the run dir adds a hash of the overrides
    entry: str                      # generate | train | evaluate
    overrides: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def key(self) -> str:
        """``<label>-<hash>``: a job with other overrides gets another run dir, so nothing stale is reused."""
        digest = hashlib.sha1(json.dumps([self.entry, *self.overrides]).encode()).hexdigest()[:8]
        return f"{self.label}-{digest}"

    def run_dir(self, jobs_dir: Path) -> Path:
        return jobs_dir / self.key

    def finished(self, jobs_dir: Path) -> bool:
        return all((self.run_dir(jobs_dir) / out).is_file() for out in self.outputs)


@contextlib.contextmanager
def study_lock(work_dir: Path) -> Iterator[None]:
    """Held while a study runs in ``work_dir``: a second run of the same study would write into the same run
    dirs. The lock goes with its process, however that ends (kill -9 included)."""
    path = work_dir / "lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StudyJobError(f"the study in {work_dir} is running in another process ({path} is locked): wait "
                                "for it, or give this one another study.name") from None
        yield


def _die_with_parent() -> None:
    """In the multirun process: end when the study ends, even by kill -9, rather than run on unsupervised."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def launch_stage(name: str, jobs: list[Job], jobs_dir: Path, log_dir: Path, launcher: str,
                 launcher_overrides: list[str]) -> list[Job]:
    """Run the unfinished ``jobs`` (all of one entry point) as one multirun; returns the jobs it ran.

    Each job's run dir is ``jobs_dir/<key>``: train resumes there from ``checkpoints/last.ckpt`` and evaluate keeps
    the episodes already written, so a stage interrupted anywhere goes on where it stopped when run again.
    Raises ``StudyJobError`` for a job that is not finished afterwards."""
    todo = [j for j in jobs if not j.finished(jobs_dir)]
    if not todo:
        return []
    entries = {j.entry for j in todo}
    if len(entries) != 1:
        raise ValueError(f"stage {name} mixes entry points {sorted(entries)}")
    jobs_file = log_dir / f"{name}.jobs.json"
    atomic_write_json(jobs_file, [[*j.overrides, f"hydra.sweep.subdir={j.key}"] for j in todo])
    log = log_dir / f"{name}.log"
    cmd = [sys.executable, "-m", f"flona.{entries.pop()}", "-m", "hydra/sweeper=job_list",
           f"hydra.sweeper.jobs_file={jobs_file}", f"hydra/launcher={launcher}", *launcher_overrides,
           f"hydra.sweep.dir={jobs_dir}"]
    with open(log, "a", encoding="utf-8") as out:
        out.write(f"\n### {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(cmd)}\n")
        out.flush()
        print(f"{name}: {len(todo)} of {len(jobs)} jobs to run (log: {log})", flush=True)
        status = subprocess.run(cmd, stdout=out, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent).returncode
    failed = [j for j in todo if not j.finished(jobs_dir)]
    if failed:
        job = failed[0]
        raise StudyJobError(f"study job {job.key} did not finish (multirun exit status {status}; "
                            f"{len(failed)} of {len(todo)} jobs of stage {name} unfinished): run dir "
                            f"{job.run_dir(jobs_dir)}, log {log}; fix the cause and run the same command again "
                            "(finished jobs are reused)")
    return todo
