"""``python -m flona.train +experiment=<name> [overrides]``: train one model of any experiment.

A training stopped by ``trainer.max_steps``, ``trainer.max_time``, Ctrl-C, SIGTERM or a SLURM job's pre-emption
signal still leaves ``checkpoints/last.ckpt`` (its last step) and ``train_metrics.json`` (what was measured, and
``stopped_by``); ``ckpt_path=last`` resumes it to the weights an uninterrupted run ends with (``flona.stopping``).
A run stopped by a signal exits with status 128 + the signal's number."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import hydra
import lightning as L
from lightning.fabric.utilities.exceptions import MisconfigurationException
from omegaconf import DictConfig

from flona.checkpoints import AtomicCheckpointIO, check_weights_fit, read_checkpoint
from flona.config import hydra_main
from flona.errors import ConfigError, config_errors
from flona.io import atomic_write_json
from flona.runs import build_callbacks, build_loggers, ensure_world, resolve_run_dir, silence_library_noise
from flona.stopping import StopAndResume, TrainingStopped

LAST = "last"  # ckpt_path=last: resume from the run dir's checkpoints/last.ckpt if there is one


def resume_checkpoint(cfg: DictConfig, run_dir: Path) -> str | None:
    """The checkpoint ``ckpt_path`` asks to resume from: a file, ``last`` (the run dir's ``checkpoints/last.ckpt``,
    or None while there is none) or None. A SLURM job that was requeued (``SLURM_RESTART_COUNT`` > 0) resumes
    from its run dir's ``last.ckpt`` even with ``ckpt_path=null``: starting over would overwrite it."""
    last = run_dir / "checkpoints" / "last.ckpt"
    if cfg.ckpt_path is None and _slurm_restarts() > 0 and last.is_file():
        print(f"requeued SLURM job (restart {_slurm_restarts()}): resuming from {last}")
        return str(last)
    if cfg.ckpt_path is None or str(cfg.ckpt_path) != LAST:
        return cfg.ckpt_path
    if not last.is_file():
        print(f"ckpt_path=last: no {last} yet, training starts from the beginning")
        return None
    print(f"ckpt_path=last: resuming from {last}")
    return str(last)


def _slurm_restarts() -> int:
    try:
        return int(os.environ.get("SLURM_RESTART_COUNT") or 0)
    except ValueError:
        return 0


def cluster_plugins() -> list:
    """On SLURM, the cluster environment that requeues the job on its pre-emption signal (SIGUSR1; the job is
    requeued once ``last.ckpt`` is written, see ``flona.stopping``); elsewhere nothing."""
    from lightning.fabric.plugins.environments import SLURMEnvironment

    if SLURMEnvironment.detect():
        return [SLURMEnvironment(auto_requeue=True, requeue_signal=signal.SIGUSR1)]
    return []


def final_metrics(trainer, stop: StopAndResume) -> dict:
    """What ``train_metrics.json`` holds: the last values of every validation (``val/``) and training (``train/``)
    metric, the epoch and step reached, and what ended the training (``stopped_by``: max_epochs, max_steps,
    max_time, early_stopping or the signal's name)."""
    source = stop.measured if stop.measured is not None else trainer.callback_metrics
    measured = {k: float(v) for k, v in source.items() if k.startswith(("val/", "train/"))}
    return {**dict(sorted(measured.items())), "epoch": int(trainer.current_epoch),
            "global_step": int(trainer.global_step), "stopped_by": stop.stopped_by}


def check_last_epoch_validated(trainer_cfg: DictConfig) -> None:
    """The last epoch must be validated: train_metrics.json and the localizer's calibrated temperature come
    from the last validation."""
    every, epochs = trainer_cfg.get("check_val_every_n_epoch"), trainer_cfg.get("max_epochs")
    if every and epochs and epochs > 0 and epochs % every:
        raise ConfigError(f"trainer.max_epochs={epochs} is not a multiple of trainer.check_val_every_n_epoch={every}: "
                          "the last epochs would not be validated, so the final metrics (and a localizer's "
                          "calibrated temperature) would describe an older network")


def train(cfg: DictConfig) -> dict:
    """Fit ``cfg.model`` on ``cfg.data``; returns what ``train_metrics.json`` holds (``final_metrics``)."""
    silence_library_noise()
    if cfg.task == "none":
        raise ConfigError(f"experiment '{cfg.experiment}' has nothing to train: evaluate it with "
                          f"python -m flona.evaluate +experiment={cfg.experiment}")
    run_dir = resolve_run_dir(cfg)
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    ensure_world(cfg)
    with config_errors("data"):
        datamodule = hydra.utils.instantiate(cfg.data)  # runs the pre-flight check unless data.check=false
    with config_errors("model"):
        model = hydra.utils.instantiate(cfg.model)
    ckpt_path = resume_checkpoint(cfg, run_dir)
    if ckpt_path is not None:
        kind = "flodiff" if cfg.task == "policy" else "localizer"
        ckpt = read_checkpoint(ckpt_path, kind, "ckpt_path", variant=cfg.model.get("variant"))
        check_weights_fit(model, ckpt, ckpt_path)
        del ckpt
    if getattr(model, "normalizer_cfg", None) is not None and model.normalizer_cfg.fit and ckpt_path is None:
        model.fit_normalizer(datamodule.training_labels())  # a resumed run restores it from the checkpoint
    check_last_epoch_validated(cfg.trainer)
    loggers = build_loggers(cfg)
    checkpoint_io, environment = AtomicCheckpointIO(), cluster_plugins()
    last = run_dir / "checkpoints" / "last.ckpt"
    stop = StopAndResume(last, seed=cfg.seed, saved_steps=checkpoint_io.saved_steps, requeue=bool(environment))
    with config_errors("trainer", MisconfigurationException):
        trainer = hydra.utils.instantiate(cfg.trainer, logger=loggers or False, plugins=[checkpoint_io, *environment],
                                          callbacks=[*build_callbacks(cfg, with_logger=bool(loggers)), stop])
    stop.attach(datamodule, trainer)
    with stop.handling_signals():
        try:
            trainer.fit(model, datamodule=datamodule, ckpt_path=ckpt_path)
        except TrainingStopped:
            for logger in trainer.loggers:  # what was logged up to the stop
                logger.save()
    metrics = final_metrics(trainer, stop)
    if trainer.is_global_zero:
        atomic_write_json(run_dir / "train_metrics.json", metrics)
        if stop.stopped_by in ("max_epochs", "early_stopping", None):
            print(f"experiment {cfg.experiment}: validation on held-out scenes after {trainer.current_epoch} epochs")
        else:
            print(f"experiment {cfg.experiment}: stopped by {stop.stopped_by} after step {trainer.global_step} "
                  f"(epoch {trainer.current_epoch}); {last} holds it: continue with ckpt_path=last and this run "
                  f"dir (hydra.run.dir={run_dir})")
        print(json.dumps(metrics, indent=1, sort_keys=True))
        print(f"run dir: {run_dir}")
    done = stop.requeue_job()  # after the requeue signal: the job goes back to the queue and resumes from last.ckpt
    if done:
        print(done)
    return metrics


def exit_status(metrics: dict) -> int:
    """0, or 128 + the signal's number for a training a signal stopped (as a shell reports a signalled command)."""
    name = metrics.get("stopped_by")
    return 128 + signal.Signals[name].value if name in signal.Signals.__members__ else 0


@hydra_main("train")
def main(cfg: DictConfig) -> None:
    status = exit_status(train(cfg))
    if status:
        raise SystemExit(status)


if __name__ == "__main__":
    main()
