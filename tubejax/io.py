"""Reading and writing tube sets.

Native layout (`.npz`), keys exactly as the `Tubes` fields:

=================  ==========  =========================================
key                shape       meaning
=================  ==========  =========================================
``position``       (N, 3)      node positions
``radius``         (N,)        node radii (>= 0)
``tangent``        (N, 3)      dp/dt at the node
``radius_tangent`` (N,)        dr/dt at the node
``segments``       (M, 2)      node index pairs (int)
``color``          (N, 3)      optional node colours
``color_tangent``  (N, 3)      optional, present iff ``color`` is
=================  ==========  =========================================

Writes are atomic: a temporary file in the target folder, then `os.replace`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ._model import Tubes

NPZ_KEYS = ("position", "radius", "tangent", "radius_tangent", "segments", "color", "color_tangent")
REQUIRED_KEYS = NPZ_KEYS[:5]


@contextlib.contextmanager
def atomic_write(path, mode="wb"):
    """Open a temporary file beside `path`; on success rename it over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def save_npz(path, arrays: dict) -> None:
    """`np.savez_compressed` through `atomic_write` (the name is kept as given)."""
    with atomic_write(path) as fh:
        np.savez_compressed(fh, **arrays)


def save(path, tubes: Tubes) -> None:
    """Write `tubes` to `path` in the native `.npz` layout (atomically)."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"cannot save {path}: only the native .npz layout is written by tubejax.save")
    arrays = {k: np.asarray(getattr(tubes, k)) for k in NPZ_KEYS if getattr(tubes, k) is not None}
    save_npz(path, arrays)


def load_npz(path, dtype=None) -> Tubes:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npz file ({exc})") from exc
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing key(s) {', '.join(missing)}; expected {', '.join(REQUIRED_KEYS)}")
    unknown = sorted(set(arrays) - set(NPZ_KEYS))
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(unknown)}")
    dtype = dtype or (arrays["position"].dtype if arrays["position"].dtype.kind == "f" else np.float32)
    try:
        return Tubes.from_arrays(
            arrays["position"],
            arrays["radius"],
            arrays["tangent"],
            arrays["radius_tangent"],
            arrays["segments"],
            arrays.get("color"),
            arrays.get("color_tangent"),
            dtype=dtype,
        )
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


#: Loaders by lower-case file extension; other modules register more formats here.
LOADERS = {".npz": load_npz}


def load(path, dtype=None) -> Tubes:
    """Read a tube set; the format is chosen by the file's extension (see `LOADERS`)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such tube file: {path}")
    ext = path.suffix.lower()
    if ext not in LOADERS:
        raise ValueError(f"{path}: unknown tube file extension {ext!r}; known: {', '.join(sorted(LOADERS))}")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty file")
    return LOADERS[ext](path, dtype=dtype)
