"""``python -m flona.train +experiment=<name> [overrides]``: train one model of any experiment."""

from __future__ import annotations

import json

import hydra
import lightning as L
from omegaconf import DictConfig

from flona.config import CONFIG_DIR, HYDRA_VERSION_BASE
from flona.io import atomic_write_json
from flona.runs import build_callbacks, build_loggers, ensure_world, resolve_run_dir, silence_library_noise


def train(cfg: DictConfig) -> dict:
    """Fit ``cfg.model`` on ``cfg.data``; returns the final validation metrics (also in ``train_metrics.json``)."""
    silence_library_noise()
    if cfg.task == "none":
        raise ValueError(f"experiment '{cfg.experiment}' has nothing to train: evaluate it with "
                         f"python -m flona.evaluate +experiment={cfg.experiment}")
    run_dir = resolve_run_dir(cfg)
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    ensure_world(cfg)
    datamodule = hydra.utils.instantiate(cfg.data)
    model = hydra.utils.instantiate(cfg.model)
    if getattr(model, "normalizer_cfg", None) is not None and model.normalizer_cfg.fit and cfg.ckpt_path is None:
        model.fit_normalizer(datamodule.training_waypoints())  # a resumed run restores it from the checkpoint
    loggers = build_loggers(cfg)
    trainer = hydra.utils.instantiate(cfg.trainer, logger=loggers or False,
                                      callbacks=build_callbacks(cfg, with_logger=bool(loggers)))
    trainer.fit(model, datamodule=datamodule, ckpt_path=cfg.ckpt_path)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    if trainer.is_global_zero:
        atomic_write_json(run_dir / "train_metrics.json", metrics)
        print(f"experiment {cfg.experiment}: validation on held-out scenes after {trainer.current_epoch} epochs")
        print(json.dumps(metrics, indent=1, sort_keys=True))
        print(f"run dir: {run_dir}")
    return metrics


@hydra.main(config_path=CONFIG_DIR, config_name="train", version_base=HYDRA_VERSION_BASE)
def main(cfg: DictConfig) -> None:
    train(cfg)


if __name__ == "__main__":
    main()
