"""``python -m flona.train +experiment=<name> [overrides]``: train one model of any experiment."""

from __future__ import annotations

import json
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

LAST = "last"  # ckpt_path=last: resume from the run dir's checkpoints/last.ckpt if there is one


def resume_checkpoint(cfg: DictConfig, run_dir: Path) -> str | None:
    """The checkpoint ``ckpt_path`` asks to resume from: a file, ``last`` (the run dir's ``checkpoints/last.ckpt``,
    or None while there is none) or None."""
    if cfg.ckpt_path is None or str(cfg.ckpt_path) != LAST:
        return cfg.ckpt_path
    last = run_dir / "checkpoints" / "last.ckpt"
    if not last.is_file():
        print(f"ckpt_path=last: no {last} yet, training starts from the beginning")
        return None
    print(f"ckpt_path=last: resuming from {last}")
    return str(last)


def check_last_epoch_validated(trainer_cfg: DictConfig) -> None:
    """The last epoch must be validated: train_metrics.json and the localizer's calibrated temperature come
    from the last validation."""
    every, epochs = trainer_cfg.get("check_val_every_n_epoch"), trainer_cfg.get("max_epochs")
    if every and epochs and epochs > 0 and epochs % every:
        raise ConfigError(f"trainer.max_epochs={epochs} is not a multiple of trainer.check_val_every_n_epoch={every}: "
                          "the last epochs would not be validated, so the final metrics (and a localizer's "
                          "calibrated temperature) would describe an older network")


def train(cfg: DictConfig) -> dict:
    """Fit ``cfg.model`` on ``cfg.data``; returns the final validation metrics (also in ``train_metrics.json``)."""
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
    with config_errors("trainer", MisconfigurationException):
        trainer = hydra.utils.instantiate(cfg.trainer, logger=loggers or False, plugins=[AtomicCheckpointIO()],
                                          callbacks=build_callbacks(cfg, with_logger=bool(loggers)))
    trainer.fit(model, datamodule=datamodule, ckpt_path=ckpt_path)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    if trainer.is_global_zero:
        atomic_write_json(run_dir / "train_metrics.json", metrics)
        print(f"experiment {cfg.experiment}: validation on held-out scenes after {trainer.current_epoch} epochs")
        print(json.dumps(metrics, indent=1, sort_keys=True))
        print(f"run dir: {run_dir}")
    return metrics


@hydra_main("train")
def main(cfg: DictConfig) -> None:
    train(cfg)


if __name__ == "__main__":
    main()
