"""``hydra/sweeper=job_list hydra.sweeper.jobs_file=<jobs.json>``: a multirun of heterogeneous jobs.

Hydra's basic sweeper runs the cartesian product of the command line's sweeps; a study needs jobs that
differ in many keys at once (experiment, checkpoint, dataset, pose source). This sweeper reads them from
``jobs_file``, a JSON list of override lists, adds the command line's overrides in front of each and hands
them to the configured launcher (basic, joblib, submitit) in one batch.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hydra.core.plugins import Plugins
from hydra.plugins.sweeper import Sweeper
from omegaconf import OmegaConf


class JobListSweeper(Sweeper):
    def __init__(self, jobs_file: str) -> None:
        super().__init__()
        self.jobs_file = Path(jobs_file)
        self.config = self.launcher = None

    def setup(self, *, hydra_context, task_function, config) -> None:
        self.config = config
        self.launcher = Plugins.instance().instantiate_launcher(hydra_context=hydra_context,
                                                                task_function=task_function, config=config)

    def sweep(self, arguments: list[str]) -> Any:
        jobs = json.loads(self.jobs_file.read_text(encoding="utf-8"))
        if not isinstance(jobs, list) or not all(isinstance(j, list) for j in jobs):
            raise ValueError(f"{self.jobs_file}: expected a JSON list of override lists")
        sweep_dir = Path(self.config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")
        results = self.launcher.launch([[*arguments, *job] for job in jobs], initial_job_idx=0)
        for r in results:  # raises the exception of a job that failed
            _ = r.return_value
        return [results]
