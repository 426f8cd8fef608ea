"""File writing that never leaves a half-written file behind, and image reading with clear errors."""

from __future__ import annotations

import io
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from flona.errors import DatasetError


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to a temporary file next to ``path``, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def create_exclusively(path: str | os.PathLike, data: bytes) -> bool:
    """Write ``path`` whole unless it exists already: written under a temporary name, then hard-linked into place,
    which fails when another process got there first (atomic on local and network file systems alike). Returns
    whether this call created it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.link(tmp, path)
        return True
    except FileExistsError:
        return False
    finally:
        Path(tmp).unlink(missing_ok=True)


def is_temporary(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a temporary file of ``atomic_write_bytes`` or ``create_exclusively`` (``.<name>.*.tmp``)."""
    name = Path(path).name
    return name.startswith(".") and name.endswith(".tmp")


def remove_tree(path: str | os.PathLike) -> None:
    """``shutil.rmtree`` that takes what another process removed meanwhile as removed."""
    def missing_is_fine(function, target, error) -> None:
        error = error[1] if isinstance(error, tuple) else error
        if not isinstance(error, FileNotFoundError):
            raise error

    if sys.version_info >= (3, 12):
        shutil.rmtree(path, onexc=missing_is_fine)
    else:
        shutil.rmtree(path, onerror=missing_is_fine)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=False) + "\n")


def atomic_save_npy(path: str | os.PathLike, array, allow_pickle: bool = False) -> None:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=allow_pickle)
    atomic_write_bytes(path, buf.getvalue())


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a (H, W) grey or (H, W, 3) RGB uint8 image (deterministic for equal input)."""
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"expected a uint8 (H, W) or (H, W, 3) image, got {image.dtype} {image.shape}")
    bgr = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write a PNG directly (use inside a staging folder that is renamed into place when complete)."""
    Path(path).write_bytes(encode_png(image))


def read_image(path: str | os.PathLike, grey: bool = False) -> np.ndarray:
    """(H, W) uint8 if ``grey`` else (H, W, 3) uint8 RGB; raises a DatasetError naming the file if it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"image not found: {path}")
    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise DatasetError(f"unreadable image (corrupt or not an image): {path}")
    return image if grey else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
