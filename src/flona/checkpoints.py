"""Reading flona's Lightning checkpoints with errors that name the file and the kind of checkpoint expected.

A checkpoint's kind is told by its hyper-parameters: a FloDiff policy (``FloDiffPolicy``) records its
``variant`` (naive | loc | loc_diff), the localizer (``F3LocLocalizer``) its depth bins (``num_bins``).
Checkpoints are read with ``weights_only=True``: tensors and plain data, never pickled code.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path, PosixPath, WindowsPath

import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

from flona.errors import CheckpointError
from flona.io import atomic_write_bytes


ZIP_MAGIC = b"PK\x03\x04"  # torch.save writes a zip archive


@dataclass(frozen=True)
class Kind:
    what: str  # for messages: "a FloDiff policy"
    marker: str  # a hyper-parameter only this kind has
    train: str  # how to get one


KINDS = {
    "flodiff": Kind("a FloDiff policy", "variant", "python -m flona.train +experiment=<loc_gt|naive|loc_diff_gt>"),
    "localizer": Kind("an F3Loc-style localizer", "num_bins", "python -m flona.train +experiment=f3loc"),
}


def kind_of(checkpoint: dict) -> str | None:
    """'flodiff', 'localizer' or None for a checkpoint dict."""
    hparams = checkpoint.get("hyper_parameters") or {}
    return next((name for name, kind in KINDS.items() if kind.marker in hparams), None)


def read_checkpoint(path: str | Path | None, kind: str | tuple[str, ...], key: str = "ckpt_path",
                    variant: str | None = None) -> dict:
    """The checkpoint dict at ``path`` once it is known to be a Lightning checkpoint of ``kind`` ('flodiff' |
    'localizer', or a tuple of kinds that will do: ``kind_of`` tells which it is), and for a FloDiff policy of
    ``variant`` when given; else a ``CheckpointError`` that names the config ``key``, the file and what was
    expected."""
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    expected = KINDS[kinds[0]]
    wanted = " or ".join(KINDS[k].what for k in kinds) + (f" of variant '{variant}'" if variant else "")
    if path is None or str(path).strip() in ("", "None", "null"):
        raise CheckpointError(f"{key} is required: set {key}=<run dir>/checkpoints/last.ckpt of {wanted} "
                              f"(train one with {expected.train})")
    path = Path(path)
    if path.is_dir():
        inside = path / "checkpoints" / "last.ckpt"
        hint = f" (the run's checkpoint is {inside})" if inside.is_file() else ""
        raise CheckpointError(f"{key}={path} is a folder, not a checkpoint file: {key} names the file of {wanted}, "
                              f"such as <run dir>/checkpoints/last.ckpt{hint}")
    if not path.is_file():
        raise CheckpointError(f"{key}: checkpoint not found: {path} (expected {wanted})")
    with open(path, "rb") as f:
        if f.read(4) != ZIP_MAGIC:
            raise CheckpointError(f"{key}: {path} is not a checkpoint (not a file torch.save wrote); expected {wanted}")
    try:
        with torch.serialization.safe_globals([PosixPath, WindowsPath]):  # data roots given as paths
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several kinds for truncated or foreign files
        reason = ("it holds pickled objects, not only tensors and plain data" if "Weights only load failed" in str(exc)
                  else "cut short or corrupt")
        raise CheckpointError(f"{key}: {path} is not a readable checkpoint ({reason}); expected {wanted}") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "hyper_parameters" not in ckpt:
        raise CheckpointError(f"{key}: {path} is not a Lightning checkpoint (no state_dict / hyper_parameters); "
                              f"expected {wanted}")
    found = kind_of(ckpt)
    if found not in kinds:
        holds = KINDS[found].what if found else "a model flona does not know"
        raise CheckpointError(f"{key}: {path} holds {holds}, expected {wanted} (train one with {expected.train})")
    got = ckpt["hyper_parameters"].get("variant")
    if variant is not None and got != variant:
        raise CheckpointError(f"{key}: {path} is a FloDiff policy of variant '{got}', this experiment needs variant "
                              f"'{variant}' (model.variant): give a checkpoint of the same experiment")
    return ckpt


def check_weights_fit(model: torch.nn.Module, ckpt: dict, path: str | Path, key: str = "ckpt_path") -> None:
    """Raise a ``CheckpointError`` if the checkpoint's weights do not fit ``model`` (other model settings)."""
    own = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    theirs = {k: tuple(v.shape) for k, v in ckpt["state_dict"].items()}
    differ = sorted(k for k in own.keys() & theirs.keys() if own[k] != theirs[k])
    missing, extra = sorted(own.keys() - theirs.keys()), sorted(theirs.keys() - own.keys())
    if differ or missing or extra:
        example = (f"{differ[0]} is {theirs[differ[0]]} there, {own[differ[0]]} here" if differ
                   else f"{(missing or extra)[0]} is {'missing' if missing else 'extra'} there")
        raise CheckpointError(f"{key}: the weights in {path} belong to a model with other settings ({example}): "
                              "use the model settings it was trained with")


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's checkpoint writer, but under a temporary name renamed into place: a run killed while it
    saves leaves the previous ``last.ckpt`` whole. ``saved_steps`` records the global step of the last
    checkpoint written to each path (resolved), by this process."""

    def __init__(self) -> None:
        super().__init__()
        self.saved_steps: dict[str, int] = {}

    def save_checkpoint(self, checkpoint: dict, path, storage_options=None) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options")
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        atomic_write_bytes(path, buffer.getvalue())
        self.saved_steps[os.path.realpath(path)] = checkpoint.get("global_step")
