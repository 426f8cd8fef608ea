"""What every run (train, evaluate) sets up the same way: run dir, dataset, loggers, callbacks, quiet logs."""

from __future__ import annotations

import json
import logging
import os
import warnings
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf, open_dict

from flona.data.reader import DatasetError, FloNaDataset
from flona.errors import ConfigError, config_errors


def silence_library_noise() -> None:
    """Tips and warnings users cannot act on (FACTS 6)."""
    for pattern in (".*LeafSpec.*", ".*does not have many workers.*", ".*log_every_n_steps.*",
                    ".*TracerWarning.*", ".*`isinstance\\(treespec, LeafSpec\\)`.*", ".*Your `IterableDataset` has `__len__`.*",
                    ".*exists and is not empty.*", ".*srun.*", ".*Total length of .*"):
        warnings.filterwarnings("ignore", message=pattern)
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
        logging.getLogger(name).addFilter(lambda r: "tip" not in r.getMessage().lower()
                                          and "litlogger" not in r.getMessage().lower())


# what a folder key names, for the error when it names a file
FOLDER_KEYS = {"data.root": "the dataset folder (scenes_<N>/, trav_maps/), or a folder to generate the default "
                            "world in",
               "run_dir": "the run's folder", "data.table_cache_dir": "the folder the ray tables are cached in",
               "pose.table_cache_dir": "the folder the ray tables are cached in"}
FILE_KEYS = ("ckpt_path", "checkpoint")  # and any key ending so: a checkpoint file (ckpt_path=last aside)


def _path_keys(node, prefix: str = ""):
    """Dotted keys of the string-valued settings of ``node`` that name folders or files (by their names: ``root``,
    ``*_dir``, ``dirpath``; ``ckpt_path``, ``checkpoint``), outside Hydra's own section."""
    for key, value in node.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        if path == "hydra":
            continue
        if isinstance(value, dict):
            yield from _path_keys(value, path)
        elif isinstance(value, str):
            kind = ("folder" if key == "root" or key.endswith("_dir") or key == "dirpath" else
                    "file" if key in FILE_KEYS else None)
            if kind:
                yield path, kind


def check_path_keys(cfg: DictConfig) -> None:
    """A path setting that names a file where a folder is meant (``data.root``, ``data.table_cache_dir``, ``run_dir``,
    ...) or a folder where a checkpoint file is meant (``ckpt_path``, ``pose.checkpoint``,
    ``evaluation.obstacles.checkpoint``) ends the run with a ``ConfigError`` naming it; paths not there yet are
    left to the code that reads or makes them."""
    raw = OmegaConf.to_container(cfg, resolve=False)
    named = sorted(_path_keys(raw), key=lambda kv: (kv[0] not in FOLDER_KEYS and kv[0] not in ("ckpt_path",)))
    for key, kind in named:  # the keys users set first (run_dir before what interpolates it)
        try:
            value = OmegaConf.select(cfg, key)
        except Exception:  # an interpolation that does not resolve: its reader says so
            continue
        if not isinstance(value, str) or value in ("", "last") or "://" in value:
            continue
        path = Path(value).expanduser()
        if kind == "folder" and path.exists() and not path.is_dir():
            what = FOLDER_KEYS.get(key, "a folder")
            raise ConfigError(f"{key}={value} is a file, not a folder: it names {what}")
        if kind == "file" and path.is_dir():
            inside = path / "checkpoints" / "last.ckpt"
            hint = f" (the run's checkpoint is {inside})" if inside.is_file() else ""
            raise ConfigError(f"{key}={value} is a folder, not a checkpoint file: it names a file such as "
                              f"<run dir>/checkpoints/last.ckpt{hint}")


def resolve_run_dir(cfg: DictConfig) -> Path:
    """``cfg.run_dir``, or the Hydra run dir when started from the command line; created and stored in cfg. The
    run's path settings are checked first (``check_path_keys``)."""
    check_path_keys(cfg)
    run_dir = cfg.get("run_dir")
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        if not HydraConfig.initialized():
            raise ConfigError("run_dir is not set: pass run_dir=<dir> when not running through the command line")
        run_dir = HydraConfig.get().runtime.output_dir
    with open_dict(cfg):
        cfg.run_dir = str(run_dir)
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    return Path(run_dir)


def ensure_world(cfg: DictConfig) -> FloNaDataset:
    """The dataset at ``data.root``; with none there, generate ``cfg.world`` there first (the embedded default)."""
    from flona.data.generation import generate_world

    root = Path(cfg.data.root)
    if root.exists() and not root.is_dir():
        raise DatasetError(f"data.root={root} is a file, not a folder: it names the dataset folder (scenes_<N>/, "
                           "trav_maps/), or a folder to generate the default world in")
    _check_world_complete(root)
    _check_camera(root, cfg)
    try:
        return FloNaDataset(root)
    except DatasetError:  # generate_world refuses a folder that holds something other than a world
        print(f"no dataset at {root}: generating world '{cfg.world.name}' there first")
        gen = cfg.get("generate", {})
        generate_world(root, cfg.world, seed=gen.get("seed", 0), workers=gen.get("workers", 2))
    return FloNaDataset(root)


def _check_camera(root: Path, cfg: DictConfig) -> None:
    """A generated world rendered with another camera than ``world.camera`` is refused: the localizer's rays and
    the obstacle sensor's columns take their angles from ``world.camera.fov``, and the run would mix the two."""
    from flona.data import layout as L

    world_file = root / L.WORLD_FILE
    try:  # the released data has none; an unreadable one is left to the reader, as world_progress does
        record = json.loads(world_file.read_text())
    except (OSError, ValueError):
        return
    found = record
    for key in ("world", "camera", "fov"):
        found = found.get(key) if isinstance(found, dict) else None
    wanted = OmegaConf.select(cfg, "world.camera.fov")
    if found is not None and wanted is not None and abs(float(found) - float(wanted)) > 1e-6:
        raise ConfigError(f"data.root={root} holds a world rendered with a {float(found):g} deg camera ({world_file}), "
                          f"but world.camera.fov is {float(wanted):g}: pass the world it was made with (world=<preset> "
                          f"or world.camera.fov={float(found):g}), or another data.root")


def _check_world_complete(root: Path) -> None:
    """A generated world still being made (its shards at work, or a generation that was stopped) is refused: a
    run would read part of it. The last job of a world writes ``trav_maps/floor_shapes.npy``."""
    from flona.data import layout as L
    from flona.data.generation import world_progress

    if not (root / L.WORLD_FILE).is_file() or L.floor_shapes_path(root).is_file():
        return
    progress = world_progress(root)
    if progress is not None and progress[0] < progress[1]:
        raise DatasetError(f"the world at {root} is not complete ({progress[0]} of {progress[1]} scenes): wait for "
                           "the jobs that make it to end, or finish it with the python -m flona.generate command "
                           f"that started it (out_dir={root})")


def build_loggers(cfg: DictConfig) -> list:
    """The loggers named in ``cfg.logger``, each given the resolved config."""
    if "wandb" in (cfg.get("logger") or {}):  # keep wandb's files in the run dir, not in ~/.cache
        for var in ("WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR", "WANDB_DIR"):
            os.environ.setdefault(var, str(Path(cfg.run_dir) / "wandb"))
        os.environ.setdefault("WANDB_SILENT", "true")
    with config_errors("logger"):
        loggers = [hydra.utils.instantiate(c) for c in (cfg.get("logger") or {}).values() if c is not None]
    params = OmegaConf.to_container(cfg, resolve=True)
    for lg in loggers:
        lg.log_hyperparams(params)
    return loggers


def build_callbacks(cfg: DictConfig, with_logger: bool = True) -> list:
    """The callbacks named in ``cfg.callbacks`` (the learning-rate monitor only when something logs)."""
    from lightning.pytorch.callbacks import LearningRateMonitor

    with config_errors("callbacks"):
        callbacks = [hydra.utils.instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c is not None]
    return [c for c in callbacks if with_logger or not isinstance(c, LearningRateMonitor)]


def log_images(loggers: list, images: dict, step: int) -> None:
    """(H, W, 3) uint8 images by key to the loggers that take images (TensorBoard, wandb; CSV does not)."""
    for logger in loggers:
        exp = getattr(logger, "experiment", None)
        for key, image in images.items():
            if hasattr(exp, "add_image"):  # TensorBoard
                exp.add_image(key, image, step, dataformats="HWC")
            elif hasattr(logger, "log_image"):  # wandb
                logger.log_image(key=key, images=[image], step=step)
