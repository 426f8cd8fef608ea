"""Hydra configuration: where the configs live, composing them in code, typed sections."""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf

from flona.errors import ConfigError, boundary, config_errors, entry_point

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "conf")
HYDRA_VERSION_BASE = "1.3"

T = TypeVar("T")


def compose(config_name: str, overrides: list[str] | None = None) -> DictConfig:
    """The config that ``python -m flona.<config_name> overrides...`` would run with (for tests, notebooks)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base=HYDRA_VERSION_BASE):
        return hydra_compose(config_name=config_name, overrides=overrides or [], return_hydra_config=False)


def hydra_main(config_name: str) -> Callable[[Callable[[DictConfig], Any]], Callable[[], Any]]:
    """``@hydra.main`` with ``conf/<config_name>.yaml`` behind the error boundary (``flona.errors``): bad input in
    the command line or in the run ends it with ``error: ...`` on stderr and exit status 2."""
    import hydra

    def wrap(task: Callable[[DictConfig], Any]) -> Callable[[], Any]:
        @functools.wraps(task)
        def guarded(cfg: DictConfig) -> Any:
            _default_start_method()
            try:
                with boundary():
                    return task(cfg)
            finally:
                _finish_wandb_run()

        return entry_point(hydra.main(config_path=CONFIG_DIR, config_name=config_name,
                                      version_base=HYDRA_VERSION_BASE)(guarded))

    return wrap


def _default_start_method() -> None:
    """A job of a parallel Hydra launcher (joblib's loky workers) inherits the launcher's own multiprocessing
    start method, which the processes it starts (data-loader, rollout and generation workers) cannot load: such
    a job goes back to Python's default, as a command started from the shell has."""
    import multiprocessing as mp

    if mp.get_start_method(allow_none=True) not in (None, *mp.get_all_start_methods()):
        mp.set_start_method(None, force=True)


def _finish_wandb_run() -> None:
    """A job ends its wandb run: the parallel launcher's workers run several jobs in one process, and a run left
    open would take the next job's logs."""
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish()


def to_dataclass(cls: type[T], node: Any, where: str) -> T:
    """Build dataclass ``cls`` from config ``node``; unknown or missing keys and the values its checks refuse
    raise a ``ConfigError`` naming ``where``."""
    values = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys: {sorted(fields)}")
    for name, f in fields.items():  # lists from YAML become tuples where the dataclass expects them
        if name in values and isinstance(values[name], list) and "tuple" in str(f.type):
            values[name] = tuple(values[name])
    with config_errors(where, TypeError):
        return cls(**values)
