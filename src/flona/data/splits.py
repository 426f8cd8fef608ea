"""Which scenes a training run validates on: ``val`` scenes of their own, never the test scenes.

Generated worlds carry a ``val/`` split (``world.val_scenes``). Data with only ``train/`` and ``test/`` (the
released FloNa data, worlds of an older flona) holds validation scenes out of ``train/``: ``data.val_scenes``
names them, or gives how many to draw (with ``data.val_scenes_seed``); ``auto`` takes the dataset's ``val/``
when it has one, else a tenth of the train scenes (at least one). The test scenes are read by
``flona.evaluate`` and ``flona.study`` alone: a checkpoint, a temperature or a normaliser chosen on them
would be fitted to the numbers it is then judged by.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flona.data.reader import FloNaDataset
from flona.errors import ConfigError

AUTO = "auto"
AUTO_SHARE = 0.1  # of the train scenes, when a dataset without val/ is validated with val_scenes=auto
TRAINING_SPLITS = ("train", "val")


def check_training_splits(train_split: str, val_split: str) -> None:
    """Training reads ``train`` and validates on ``val``; ``test`` is refused, saying why."""
    for key, value in (("data.train_split", train_split), ("data.val_split", val_split)):
        if value == "test":
            raise ConfigError(f"{key}=test: training and validation never read the test scenes (a checkpoint, "
                              "temperature or normaliser chosen on them is fitted to the numbers it is judged by); "
                              "validation reads 'val' (held out of train with data.val_scenes where the data "
                              "has no val split), and only flona.evaluate and flona.study read 'test'")
        if value not in TRAINING_SPLITS:
            raise ConfigError(f"{key} must be one of {list(TRAINING_SPLITS)}, got {value!r}")
    if train_split == val_split:
        raise ConfigError(f"data.train_split and data.val_split are both {train_split!r}: validation needs scenes "
                          "of its own")


def validation_holdout(root, val_scenes: str | int | Sequence[str] = AUTO, seed: int = 0,
                       announce: bool = True) -> tuple[str, ...]:
    """The train scenes held out as ``val`` (empty when the dataset has a ``val/`` split of its own).

    ``val_scenes``: ``auto``, a count, or a list of train scene names (see the module doc). ``announce``
    prints which scenes are held out, so a run on data without ``val/`` says where its validation comes from.
    """
    ds = root if isinstance(root, FloNaDataset) else FloNaDataset(root)
    own = [e.name for e in ds.scenes("val")]
    train = [e.name for e in ds.scenes("train")]
    if own:
        if val_scenes != AUTO:
            raise ConfigError(f"data.val_scenes={val_scenes!r}: {ds.root} has a val split of its own "
                              f"({len(own)} scenes); leave data.val_scenes at 'auto'")
        return ()
    if isinstance(val_scenes, str) and val_scenes != AUTO:
        raise ConfigError(f"data.val_scenes must be 'auto', a number of scenes or a list of train scene names, "
                          f"got {val_scenes!r}")
    if val_scenes == AUTO or (isinstance(val_scenes, int) and not isinstance(val_scenes, bool)):
        count = max(1, round(AUTO_SHARE * len(train))) if val_scenes == AUTO else int(val_scenes)
        if not 1 <= count < len(train):
            raise ConfigError(f"data.val_scenes={val_scenes!r}: {ds.root} has {len(train)} train scenes and no val "
                              "split; hold out at least 1 and leave at least 1 to train on")
        names = sorted(np.random.default_rng(seed).choice(train, count, replace=False).tolist())
    else:
        names = [str(n) for n in val_scenes]
        unknown = [n for n in names if n not in train]
        if unknown or not names or len(set(names)) != len(names) or len(names) >= len(train):
            raise ConfigError(f"data.val_scenes must name distinct train scenes of {ds.root}, leaving some to train "
                              f"on; not train scenes: {unknown}; train scenes: {train}")
        names = sorted(names)
    if announce:
        print(f"{ds.root} has no val split: validating on {len(names)} of its {len(train)} train scenes, held out "
              f"of training (data.val_scenes={val_scenes!r}): {', '.join(names)}")
    return tuple(names)
