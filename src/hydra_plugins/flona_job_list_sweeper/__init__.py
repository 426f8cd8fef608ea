"""A Hydra sweeper that launches a given list of jobs, each with its own overrides (``hydra/sweeper=job_list``)."""
