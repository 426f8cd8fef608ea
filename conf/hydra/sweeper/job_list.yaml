# A multirun of the jobs listed in jobs_file (a JSON list of override lists), each with its own overrides.
_target_: hydra_plugins.flona_job_list_sweeper.job_list_sweeper.JobListSweeper
jobs_file: ???
