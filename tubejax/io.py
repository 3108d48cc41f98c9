"""Reading and writing tube sets, in the input's own space and with every per-point scalar.

Native layout (`.npz`), keys as the `Tubes` fields:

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
``values``         (N, K)      optional per-node scalars (a spline each)
``value_tangent``  (N, K)      optional, present iff ``values`` is
``value_names``    (K,)        the scalars' names (unicode strings)
``affine``         (4, 4)      optional: the source file's voxel -> RAS+ mm
``dimensions``     (3,)        with it: the reference volume's voxel counts
``voxel_sizes``    (3,)        with it: mm per voxel
``voxel_order``    ()          with it: e.g. ``RAS`` (unicode string)
``header_fields``  ()          with it: JSON, the source format and its other fields
=================  ==========  =========================================

The last five are the `Header` (`tubejax._header`) of a `.trk` / `.tck` input, kept so
that output written later goes back into that space.

Other formats (`load` picks by extension through `LOADERS`, `save` through `SAVERS`;
`load_polylines` / `save_polylines` read and write the raw polylines that fitting takes):

- ``.csv`` polylines, one point per row, a header row naming the columns. Required
  ``tube`` (integer id), ``x``, ``y``, ``z``; optional ``radius`` (>= 0); every other
  column is a named per-point scalar (``value`` is the one coloured through viridis over
  the file's range when loaded as tubes). Columns in any order; lines starting with ``#``
  are comments. The rows of one tube are contiguous and in curve order. Loaded as tubes:
  Catmull-Rom through every point, scalars kept as `Tubes.values`.
- ``.trk`` (TrackVis) and ``.tck`` (MRtrix) streamlines through nibabel, in RAS+ mm, with
  the file's `Header` (affine, dimensions, voxel sizes, voxel order; a `.tck`'s other
  header lines). Every per-point scalar of a `.trk` is kept: ``radius`` is the radius, any
  other is a named scalar (a scalar of C > 1 columns becomes ``name[0]`` .. ``name[C-1]``,
  regrouped when written); per-streamline properties become per-point scalars constant
  along their streamline. ``.tck`` has no per-point data. Without radius:
  `DEFAULT_RADIUS_FRACTION` of the bounding-box diagonal.

  Tubes written as ``.trk`` / ``.tck`` (`save_tubes_streamlines`): a Hermite tube is not a
  polyline, so each chain is written as its centre curve resampled (`_polylines.resample`):
  every node is a point, the points between are at most ``step`` apart (equal arc length
  within a segment), or, without a step, close enough for the chord error. A ``.trk`` gets
  ``radius`` and every scalar at every point, and the exact Hermite nodes in one more
  per-point field, ``tubejax_hermite`` (`HERMITE_COLUMNS`: the point's segment within its
  streamline and parameter t; at nodes, where t = 0, the tangents of position, radius,
  colour and scalars and the colour), so `load` of that `.trk` restores the tubes exactly
  (float32). A file whose points no longer lie on the curve those columns describe (moved
  or resampled by another tool) is loaded from its points instead, with a warning. A
  ``.tck`` keeps the resampled centre curve only (the format has no per-point data).
- ``.bezdat`` (OnTubeVis): a ``BezDatA 1.0`` header line, then ``PT x y z r R G B``
  lines (points; colour channels 0..255) and ``BC i0 i1 i2 i3`` lines (one cubic Bezier
  segment by point index). Hermite tangents are ``3 (b1 - b0)`` and ``3 (b3 - b2)``; a
  point shared by consecutive segments with equal tangents is one node, otherwise it is
  duplicated (a corner). Written back exactly (Hermite and cubic Bezier are one form).
- ``.ply`` (binary), ``.obj``, ``.vtp`` (VTK XML PolyData): a tessellated mesh of the
  tube surface for other tools, written only (`tubejax.mesh`).

Errors (all `ValueError` naming the file, `FileNotFoundError` for a missing file): empty
file, no points, a polyline with fewer than two points, NaN or inf values, negative radii,
scalars without one number per point, reserved scalar names, unknown extension, truncated
or malformed content (with the row / line where known).

Writes are atomic (`atomic_write`): a temporary file in the target folder, then
`os.replace`, with the permissions a plain `open` gives (0666 less the umask). Inside
`atomic_group()` the renames wait until the whole group has been written, so a command that
writes several files leaves all of them or none. `read_npz` is the one reader of `.npz`
archives (clear messages for a text file renamed `.npz`, a lone `.npy`, object arrays);
`save_image` writes PNG, JPEG, TIFF or BMP by extension (`IMAGE_FORMATS`).
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import re
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ._header import Header
from ._model import Tubes
from ._polylines import DEFAULT_RADIUS_FRACTION, Polylines, chains, polylines_from_tubes, resample

TUBE_KEYS = ("position", "radius", "tangent", "radius_tangent", "segments", "color", "color_tangent", "values", "value_tangent", "value_names")
NPZ_KEYS = TUBE_KEYS + Header.NPZ_KEYS
REQUIRED_KEYS = NPZ_KEYS[:5]


#: The pending renames of the innermost `atomic_group` (None outside one).
_GROUP: contextvars.ContextVar[list | None] = contextvars.ContextVar("tubejax_atomic_group", default=None)


def _umask() -> int:
    """The process umask (read without changing it where /proc has it)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _unlink(path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


@contextlib.contextmanager
def atomic_write(path, mode="wb"):
    """Open a temporary file beside `path`; on success rename it over `path`.

    The file gets 0666 less the umask (what `open` would give), not `mkstemp`'s 0600. On
    any exception (Ctrl-C included) the temporary file is removed and `path` is untouched.
    Inside `atomic_group()` the rename is deferred to the end of the group.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, mode) as fh:
            yield fh
        group = _GROUP.get()
        if group is None:
            os.replace(tmp, path)
        else:
            group.append((tmp, path))
    except BaseException:
        _unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_group():
    """Make every `atomic_write` in the block land together: each keeps its temporary file
    until the block ends without an exception, then all are renamed into place; after an
    exception none is (so `render --buffers` never leaves the image without its buffers).
    A nested group joins the outer one."""
    if _GROUP.get() is not None:
        yield
        return
    group: list = []
    token = _GROUP.set(group)
    try:
        yield
    except BaseException:
        for tmp, _ in group:
            _unlink(tmp)
        raise
    finally:
        _GROUP.reset(token)
    try:
        for k, (tmp, path) in enumerate(group):
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in group[k:]:
            _unlink(tmp)
        raise


def read_npz(path) -> dict:
    """Every array of an `.npz` archive, as numpy arrays.

    `ValueError` naming the file when it is empty, not a zip archive (e.g. a text file
    renamed `.npz`), a single `.npy` array, truncated, holds object arrays (pickles, which
    are never loaded) or members that are not arrays; `FileNotFoundError` when missing.
    """
    path = Path(path)
    _check_nonempty(path)
    with open(path, "rb") as fh:
        head = fh.read(6)
    if head.startswith(b"\x93NUMPY"):
        raise ValueError(f"{path}: a single .npy array, not an .npz archive of named arrays")
    if not head.startswith(b"PK"):
        raise ValueError(f"{path}: not an .npz archive (no zip signature; a text or other file renamed .npz?)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except ValueError as exc:
        if "pickle" in str(exc):
            raise ValueError(f"{path}: holds object arrays (pickled Python objects), which are not read; store plain numeric arrays") from None
        raise ValueError(f"{path}: not a readable .npz archive ({exc})") from None
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise ValueError(f"{path}: truncated or damaged .npz archive ({type(exc).__name__}: {exc})") from None
    bad = [k for k, v in arrays.items() if not isinstance(v, np.ndarray)]
    if bad:
        raise ValueError(f"{path}: member(s) {', '.join(bad)} are not .npy arrays")
    return arrays


#: Image writers by extension: Pillow format names (JPEG without alpha, quality 95).
IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF", ".bmp": "BMP"}


def save_image(path, color, format: str | None = None) -> Path:
    """Write an `(H,W,3)` float image in [0,1] atomically; the format follows the extension
    (`IMAGE_FORMATS`), or `format` (a Pillow format name) when given."""
    from PIL import Image as PILImage

    path = Path(path)
    if format is None:
        format = IMAGE_FORMATS.get(path.suffix.lower())
        if format is None:
            raise ValueError(f"cannot write {path}: unknown image extension {path.suffix!r}; known: {', '.join(IMAGE_FORMATS)}")
    arr = (np.clip(np.asarray(color), 0, 1) * 255 + 0.5).astype(np.uint8)
    options = {"quality": 95} if format == "JPEG" else {}
    with atomic_write(path) as fh:
        PILImage.fromarray(arr).save(fh, format=format, **options)
    return path


def save_npz(path, arrays: dict) -> None:
    """`np.savez_compressed` through `atomic_write` (the name is kept as given)."""
    with atomic_write(path) as fh:
        np.savez_compressed(fh, **arrays)


def save(path, tubes: Tubes, **options) -> None:
    """Write `tubes` to `path` (atomically); the format is chosen by extension (see `SAVERS`).

    `options` go to the writer: ``step`` / ``chord_error`` for `.trk` / `.tck` (the
    resampling), ``chord_error`` for the meshes (`.ply`, `.obj`, `.vtp`); `SAVE_OPTIONS`
    lists them."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in SAVERS:
        raise ValueError(f"cannot save {path}: unknown tube file extension {ext!r}; writable: {', '.join(sorted(SAVERS))}")
    unknown = sorted(k for k, v in options.items() if v is not None and k not in SAVE_OPTIONS.get(ext, ()))
    if unknown:
        raise ValueError(f"cannot save {path}: option(s) {', '.join(unknown)} do not apply to {ext} (options there: {', '.join(SAVE_OPTIONS.get(ext, ())) or 'none'})")
    SAVERS[ext](path, tubes, **{k: v for k, v in options.items() if v is not None})


def save_tubes_npz(path, tubes: Tubes) -> None:
    """The native `.npz` layout (the header's keys when the tubes have one)."""
    arrays = {k: np.asarray(getattr(tubes, k)) for k in TUBE_KEYS[:-1] if getattr(tubes, k) is not None}
    if tubes.values is not None:
        arrays["value_names"] = np.array(tubes.value_names, dtype=str).reshape(-1)
    if tubes.header is not None:
        arrays.update(tubes.header.to_arrays())
    save_npz(path, arrays)


def load_npz(path, dtype=None) -> Tubes:
    path = Path(path)
    arrays = read_npz(path)
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing key(s) {', '.join(missing)}; expected {', '.join(REQUIRED_KEYS)}")
    unknown = sorted(set(arrays) - set(NPZ_KEYS))
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(unknown)}")
    dtype = dtype or (arrays["position"].dtype if arrays["position"].dtype.kind == "f" else np.float32)
    names = arrays.get("value_names")
    if names is not None and names.dtype.kind != "U":
        raise ValueError(f"{path}: value_names must be an array of strings, got dtype {names.dtype}")
    try:
        return Tubes.from_arrays(
            arrays["position"],
            arrays["radius"],
            arrays["tangent"],
            arrays["radius_tangent"],
            arrays["segments"],
            arrays.get("color"),
            arrays.get("color_tangent"),
            values=arrays.get("values"),
            value_tangent=arrays.get("value_tangent"),
            value_names=None if names is None else tuple(str(n) for n in names.reshape(-1)),
            header=Header.from_arrays(arrays),
            dtype=dtype,
        )
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


def _check_nonempty(path: Path) -> None:
    if not path.exists():
        raise FileNotFoundError(f"no such file: {path}")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty file")


def _wrap(path: Path, fn, *args):
    """Run a reader; re-raise its `ValueError` with the file name in front."""
    try:
        return fn(*args)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from exc


# ---------------------------------------------------------------- CSV polylines

CSV_REQUIRED = ("tube", "x", "y", "z")
CSV_OPTIONAL = ("radius",)


def load_csv_polylines(path) -> Polylines:
    """Polylines from a CSV file (columns documented in the module docstring)."""
    path = Path(path)
    _check_nonempty(path)
    with open(path, newline="") as fh:
        lines = fh.read().splitlines()
    body = [(n + 1, ln) for n, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise ValueError(f"{path}: no header row and no points (only comments or blank lines)")
    header_line = body[0][0]
    header = [h.strip() for h in body[0][1].split(",")]
    header = [h.lower() if h.lower() in CSV_REQUIRED + CSV_OPTIONAL else h for h in header]  # scalars keep their case
    missing = [c for c in CSV_REQUIRED if c not in header]
    if missing:
        raise ValueError(f"{path}: line {header_line}: header {header} lacks column(s) {', '.join(missing)}; expected {', '.join(CSV_REQUIRED)}, optionally {', '.join(CSV_OPTIONAL)} and any named scalars")
    if len(set(header)) != len(header) or "" in header:
        raise ValueError(f"{path}: line {header_line}: repeated or empty column names in header {header}")
    rows = body[1:]
    if not rows:
        raise ValueError(f"{path}: header but no points")
    ncol = len(header)
    data = np.empty((len(rows), ncol), np.float64)
    for r, (lineno, ln) in enumerate(rows):
        fields = ln.split(",")
        if len(fields) != ncol:
            what = "truncated" if r == len(rows) - 1 and len(fields) < ncol else "malformed"
            raise ValueError(f"{path}: line {lineno}: {len(fields)} field(s), expected {ncol} ({what} row)")
        try:
            data[r] = [float(f) for f in fields]
        except ValueError as exc:
            raise ValueError(f"{path}: line {lineno}: not a number ({exc})") from None
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"{path}: line {rows[r][0]}: column {header[c]!r} is not finite ({data[r, c]})")
    col = {h: data[:, i] for i, h in enumerate(header)}
    ids = col["tube"]
    if np.any(ids != np.round(ids)):
        r = int(np.flatnonzero(ids != np.round(ids))[0])
        raise ValueError(f"{path}: line {rows[r][0]}: tube id {ids[r]} is not an integer")
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    run_ids = ids[starts]
    if len(np.unique(run_ids)) != len(run_ids):
        vals, first = np.unique(run_ids, return_index=True)
        dup = next(v for v in run_ids if (run_ids == v).sum() > 1)
        where = [rows[starts[k]][0] for k in np.flatnonzero(run_ids == dup)[:2]]
        raise ValueError(f"{path}: tube {int(dup)} appears in separate runs of rows (lines {where[0]} and {where[1]}); the rows of one tube must be contiguous")
    bounds = np.r_[starts, len(ids)]
    pts = np.stack([col["x"], col["y"], col["z"]], axis=1)
    for k in range(len(starts)):
        if bounds[k + 1] - bounds[k] < 2:
            raise ValueError(f"{path}: line {rows[starts[k]][0]}: tube {int(run_ids[k])} has 1 point; a tube needs at least 2")
    sl = [slice(bounds[k], bounds[k + 1]) for k in range(len(starts))]
    rad = tuple(col["radius"][s] for s in sl) if "radius" in col else None
    scalars = {h: tuple(col[h][s] for s in sl) for h in header if h not in CSV_REQUIRED + CSV_OPTIONAL}
    return _wrap(path, lambda: Polylines(tuple(pts[s] for s in sl), rad, scalars=scalars))


def save_csv_polylines(path, polylines: Polylines) -> None:
    """Write polylines as CSV (`tube,x,y,z[,radius][,scalar...]`, 17 significant digits), atomically."""
    extra = ([("radius", polylines.radius)] if polylines.radius is not None else []) + list(polylines.scalars.items())
    cols = ["tube", "x", "y", "z"] + [name for name, _ in extra]
    parts = []
    for k, p in enumerate(polylines.points):
        block = [np.full((len(p), 1), k, np.float64), p] + [arrs[k][:, None] for _, arrs in extra]
        parts.append(np.concatenate(block, axis=1))
    data = np.concatenate(parts)
    with atomic_write(path, "w") as fh:
        fh.write(",".join(cols) + "\n")
        for row in data:
            fh.write(f"{int(row[0])}," + ",".join(repr(float(v)) for v in row[1:]) + "\n")


# ---------------------------------------------------------------- .trk / .tck (nibabel)

#: The per-point field of a `.trk` written from tubes that holds the exact Hermite nodes.
HERMITE_FIELD = "tubejax_hermite"
#: Its columns, in order: the point's segment within its streamline and its parameter t
#: there (a node has t = 0; the last point is segment = segment count, t = 0), then at nodes
#: (zero elsewhere) dp/dt, dr/dt, colour and d colour/dt (only when the tubes have colour)
#: and one d value/dt per scalar, in the file's scalar order (`_file_order`).
HERMITE_COLUMNS = ("segment", "t", "tangent_x", "tangent_y", "tangent_z", "radius_tangent", "(color_r, color_g, color_b, color_tangent_r, color_tangent_g, color_tangent_b)", "(value_tangent per scalar)")
#: A `.trk` holds at most this many named per-point fields (nibabel's and TrackVis's limit),
#: each name at most `TRK_NAME_LENGTH` bytes including ``\0`` and the column count.
TRK_MAX_FIELDS = 10
TRK_NAME_LENGTH = 20
#: Restored Hermite nodes must reproduce the file's points to this fraction of the largest
#: coordinate (float32 storage gives about 1e-7); a file edited by another tool does not.
STALE_TOLERANCE = 1e-5

_COLUMN = re.compile(r"^(.*)\[(\d+)\]$")


def _groups(names) -> dict:
    """Scalar names grouped into the `.trk` fields they are written as: ``name[0]`` ..
    ``name[C-1]`` (complete, in order) form one C-column field ``name``; any other name is
    a field of its own. Fields in the order nibabel writes them (sorted)."""
    names = list(names)
    groups: dict = {}
    for name in names:
        m = _COLUMN.match(name)
        groups.setdefault(m.group(1) if m else name, []).append(name)
    out = {}
    for base, members in groups.items():
        whole = [f"{base}[{c}]" for c in range(len(members))]
        if members == whole and base not in names:
            out[base] = members
        else:
            out.update({n: [n] for n in members})
    return {k: out[k] for k in sorted(out)}


def _file_order(names) -> list:
    """The order in which scalars `names` come back from a `.trk` this module writes."""
    return [n for members in _groups(names).values() for n in members]


def _open_tractogram(path: Path, lazy: bool):
    import nibabel as nib

    _check_nonempty(path)
    try:
        return nib.streamlines.load(str(path), lazy_load=lazy)
    except Exception as exc:  # nibabel raises many types (HeaderError, DataError, TypeError) on bad bytes
        raise ValueError(f"{path}: truncated or unreadable {path.suffix} file ({type(exc).__name__}: {exc})") from exc


def _columns(name: str, arr) -> dict:
    """One `.trk` field as named scalars: ``name``, or ``name[c]`` per column."""
    a = np.asarray(arr, np.float64)
    a = a.reshape(len(a), -1) if a.ndim != 1 else a[:, None]
    return {name: a[:, 0]} if a.shape[1] == 1 else {f"{name}[{c}]": a[:, c] for c in range(a.shape[1])}


def iter_streamlines(path, chunk: int | None = None, *, lazy: bool = True, hermite: bool = False):
    """Polylines of a `.trk` / `.tck` file, `chunk` streamlines at a time (all at once when
    None), with every per-point scalar, per-streamline properties as constant scalars, and
    the file's `Header`. Read lazily (`lazy`, nibabel's `lazy_load`) one chunk in memory at a
    time. With `hermite`, yields `(polylines, columns)`: the `HERMITE_FIELD` per polyline, or
    None when the file has none."""
    path = Path(path)
    obj = _open_tractogram(path, lazy)
    header = _wrap(path, Header.from_nibabel, obj.header, path.suffix.lower())
    tract = obj.tractogram
    # `streamlines` applies the file's affine (to RAS+ mm); iterating the tractogram's items would not.
    point_names = list(tract.data_per_point.keys())
    line_names = list(tract.data_per_streamline.keys())
    clash = sorted(set(point_names) & set(line_names))
    if clash:
        raise ValueError(f"{path}: {clash[0]!r} is both a per-point scalar and a per-streamline property")
    sources = [tract.data_per_point[n] for n in point_names] + [tract.data_per_streamline[n] for n in line_names]

    def build(rows):
        pts = tuple(s for s, _ in rows)
        fields: dict = {}
        for i, name in enumerate(point_names + line_names):
            if i < len(point_names):
                fields[name] = [d[i] for _, d in rows]
            else:  # a property: its value at every point of its streamline
                fields[name] = [np.tile(np.asarray(d[i], np.float64).reshape(1, -1), (len(s), 1)) for s, d in rows]
        extras = fields.pop(HERMITE_FIELD, None)
        radius = fields.pop("radius", None)
        if radius is not None:
            if any(np.size(r) != len(s) for r, s in zip(radius, pts)):
                raise ValueError(f"{path}: the radius field must have one column")
            radius = tuple(np.asarray(r, np.float64).reshape(-1) for r in radius)
        scalars: dict = {}
        for name, per_line in fields.items():
            cols = [_columns(name, a) for a in per_line]
            for key in cols[0]:
                scalars[key] = tuple(c[key] for c in cols)
        pl = _wrap(path, lambda: Polylines(pts, radius, scalars=scalars, header=header))
        if not hermite:
            return pl
        return pl, None if extras is None else tuple(np.asarray(e, np.float64).reshape(len(s), -1) for e, s in zip(extras, pts))

    rows, index = [], 0
    try:
        for s, *data in zip(tract.streamlines, *sources):
            s = np.asarray(s, np.float64)
            if len(s) < 2:
                raise ValueError(f"{path}: streamline {index} has {len(s)} point(s); a tube needs at least 2")
            rows.append((s, data))
            index += 1
            if chunk is not None and len(rows) == chunk:
                yield build(rows)
                rows = []
    except ValueError:
        raise
    except Exception as exc:
        raise ValueError(f"{path}: truncated or unreadable {path.suffix} file near streamline {index} ({type(exc).__name__}: {exc})") from exc
    expected = obj.header.get("nb_streamlines")
    if expected is not None and int(expected) > 0 and int(expected) != index:
        raise ValueError(f"{path}: header announces {int(expected)} streamlines, file holds {index} (truncated?)")
    if index == 0:
        raise ValueError(f"{path}: no streamlines")
    if rows:
        yield build(rows)


def load_streamlines(path) -> Polylines:
    """Polylines from a TrackVis `.trk` or MRtrix `.tck` file (RAS+ mm, through nibabel),
    with all their scalars and the file's header (`iter_streamlines`)."""
    return next(iter_streamlines(path, lazy=False))


def load_streamline_tubes(path, dtype=None) -> Tubes:
    """Tubes from a `.trk` / `.tck`: the exact Hermite nodes where the file has the
    `HERMITE_FIELD` (written by `save_tubes_streamlines`) and its points still lie on that
    curve, else Catmull-Rom through every point."""
    path = Path(path)
    polylines, extras = next(iter_streamlines(path, lazy=False, hermite=True))
    if extras is not None:
        tubes, problem = _restore(polylines, extras, dtype or np.float32)
        if tubes is not None:
            return tubes
        import warnings

        warnings.warn(f"{path}: the exact tube nodes in {HERMITE_FIELD!r} do not match the streamlines ({problem}; edited by another tool?); using Catmull-Rom through the points", stacklevel=2)
    return polylines.to_tubes(dtype=dtype)


def _restore(polylines: Polylines, extras: tuple, dtype) -> tuple[Tubes | None, str]:
    """The tubes `save_tubes_streamlines` wrote, from its `HERMITE_FIELD` columns; `(None,
    why)` when they do not describe the file's points."""
    from ._polylines import evaluate

    k = len(polylines.scalar_names)
    width = extras[0].shape[1]
    if width not in (6 + k, 12 + k) or any(e.shape[1] != width for e in extras):
        return None, f"{width} columns for {k} scalar(s)"
    color = width == 12 + k
    table = polylines.scalar_table()
    parts = {n: [] for n in ("position", "radius", "tangent", "radius_tangent", "color", "color_tangent", "values", "value_tangent", "segments", "where")}
    offset = 0
    for i, (p, r, e) in enumerate(zip(polylines.points, polylines.radii(), extras)):
        node = e[:, 1] == 0
        count = int(node.sum())
        if count < 2 or not np.array_equal(e[node, 0], np.arange(count)) or not node[0] or not node[-1]:
            return None, f"streamline {i}: nodes not numbered 0, 1, ... with the ends among them"
        parts["position"].append(p[node])
        parts["radius"].append(r[node])
        parts["tangent"].append(e[node, 2:5])
        parts["radius_tangent"].append(e[node, 5])
        if color:
            parts["color"].append(e[node, 6:9])
            parts["color_tangent"].append(e[node, 9:12])
        if k:
            parts["values"].append(table[i][node])
            parts["value_tangent"].append(e[node, width - k :])
        parts["segments"].append(offset + np.stack([np.arange(count - 1), np.arange(1, count)], axis=1))
        local = np.minimum(e[:, 0], count - 2)  # the last point is the end of the last segment
        parts["where"].append(np.stack([offset - i + local, np.where(e[:, 0] > count - 2, 1.0, e[:, 1])], axis=1))
        offset += count
    cat = {n: np.concatenate(v) if v else None for n, v in parts.items()}
    try:
        tubes = Tubes.from_arrays(
            cat["position"], cat["radius"], cat["tangent"], cat["radius_tangent"], cat["segments"], cat["color"], cat["color_tangent"],
            values=cat["values"], value_tangent=cat["value_tangent"], value_names=polylines.scalar_names if k else None, header=polylines.header, dtype=dtype,
        )
    except ValueError as exc:
        return None, str(exc)
    points = np.concatenate(polylines.points)
    on_curve = evaluate(tubes, cat["where"][:, 0].astype(np.int64), cat["where"][:, 1])["position"]
    error = float(np.abs(on_curve - points).max())
    bound = STALE_TOLERANCE * max(1.0, float(np.abs(points).max()))
    if error > bound:
        return None, f"points up to {error:.3g} off the curve, more than {bound:.3g}"
    return tubes, ""


def save_streamlines(path, polylines: Polylines, extra: dict | None = None) -> None:
    """Write `.trk` (radius and every scalar as per-point fields, `extra` fields too:
    name -> one `(K, C)` array per polyline) or `.tck` (points only), in the polylines'
    header's space (identity without one), atomically."""
    import nibabel as nib
    from nibabel.streamlines import Tractogram

    path = Path(path)
    ext = path.suffix.lower()
    dpp = {}
    if ext == ".trk":
        if polylines.radius is not None:
            dpp["radius"] = [np.asarray(a, np.float32)[:, None] for a in polylines.radius]
        for base, members in _groups(polylines.scalar_names).items():
            dpp[base] = [np.stack([polylines.scalars[n][k] for n in members], axis=1).astype(np.float32) for k in range(len(polylines))]
        dpp.update({name: [np.asarray(a, np.float32) for a in arrs] for name, arrs in (extra or {}).items()})
        if len(dpp) > TRK_MAX_FIELDS:
            raise ValueError(f"cannot write {path}: a .trk holds at most {TRK_MAX_FIELDS} named per-point fields, these are {len(dpp)} ({', '.join(dpp)}); write .npz to keep them all")
        for name, arrs in dpp.items():
            width = arrs[0].shape[1]
            if len(name.encode("latin-1", "replace")) + (len(str(width)) + 1 if width > 1 else 0) > TRK_NAME_LENGTH:
                raise ValueError(f"cannot write {path}: scalar name {name!r} is too long for a .trk ({TRK_NAME_LENGTH} bytes including the column count)")
    header = None if polylines.header is None else polylines.header.to_nibabel(ext)
    tract = Tractogram([np.asarray(p, np.float32) for p in polylines.points], data_per_point=dpp, affine_to_rasmm=np.eye(4))
    fmt = nib.streamlines.TrkFile if ext == ".trk" else nib.streamlines.TckFile
    with atomic_write(path) as fh:
        fmt(tract, header=header).save(fh)


def save_tubes_streamlines(path, tubes: Tubes, step: float | None = None, chord_error: float | None = None) -> None:
    """Tubes as `.trk` / `.tck` streamlines (module docstring): each chain's centre curve
    resampled (`resample`: points at most `step` apart, or within `chord_error`), with
    radius, scalars and, in a `.trk`, the exact nodes (`HERMITE_FIELD`)."""
    path = Path(path)
    polylines, where = resample(tubes, step, chord_error)
    if path.suffix.lower() == ".tck":
        save_streamlines(path, polylines)
        return
    seg = np.asarray(tubes.segments)
    node_fields = [np.asarray(tubes.tangent), np.asarray(tubes.radius_tangent)[:, None]]
    if tubes.color is not None:
        node_fields += [np.asarray(tubes.color), np.asarray(tubes.color_tangent)]
    if tubes.values is not None:
        order = [tubes.value_names.index(n) for n in _file_order(tubes.value_names)]
        node_fields.append(np.asarray(tubes.value_tangent)[:, order])
    per_node = np.concatenate([np.asarray(f, np.float64) for f in node_fields], axis=1)
    columns = []
    for chain, w in zip(chains(tubes), where):
        s, t = w[:, 0].astype(np.int64), w[:, 1]
        is_node = (t == 0) | (t == 1)
        local = np.where(t == 1, s - chain[0] + 1, s - chain[0])
        node = np.where(t == 1, seg[s, 1], seg[s, 0])
        data = np.where(is_node[:, None], per_node[node], 0.0)
        columns.append(np.concatenate([local[:, None], np.where(t == 1, 0.0, t)[:, None], data], axis=1))
    save_streamlines(path, polylines, {HERMITE_FIELD: columns})


# ---------------------------------------------------------------- .bezdat (OnTubeVis)

BEZDAT_HEADER = "BezDatA 1.0"


def load_bezdat(path, dtype=None) -> Tubes:
    """Tubes from an OnTubeVis `.bezdat` file (see the module docstring)."""
    path = Path(path)
    _check_nonempty(path)
    with open(path) as fh:
        lines = fh.read().splitlines()
    first = next(((n + 1, ln.strip()) for n, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        raise ValueError(f"{path}: empty file (only blank lines)")
    if first[1] != BEZDAT_HEADER:
        raise ValueError(f"{path}: line {first[0]}: expected header {BEZDAT_HEADER!r}, got {first[1][:40]!r}")
    pts, bcs = [], []
    for n, ln in enumerate(lines[first[0]:], start=first[0] + 1):
        f = ln.split()
        if not f:
            continue
        want = {"PT": 8, "BC": 5}.get(f[0])
        if want is None:
            raise ValueError(f"{path}: line {n}: unknown record {f[0]!r} (expected PT or BC)")
        if len(f) != want:
            raise ValueError(f"{path}: line {n}: {f[0]} record with {len(f) - 1} value(s), expected {want - 1} (truncated?)")
        try:
            vals = [float(v) for v in f[1:]] if f[0] == "PT" else [int(v) for v in f[1:]]
        except ValueError as exc:
            raise ValueError(f"{path}: line {n}: bad number ({exc})") from None
        (pts if f[0] == "PT" else bcs).append((n, vals))
    if not pts:
        raise ValueError(f"{path}: no points (PT records)")
    if not bcs:
        raise ValueError(f"{path}: no segments (BC records)")
    P = np.array([v for _, v in pts], np.float64)
    bad = ~np.isfinite(P)
    if bad.any():
        r = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(f"{path}: line {pts[r][0]}: point {r} is not finite: {P[r].tolist()}")
    B = np.array([v for _, v in bcs], np.int64)
    out = (B < 0) | (B >= len(P))
    if out.any():
        r = int(np.flatnonzero(out.any(axis=1))[0])
        raise ValueError(f"{path}: line {bcs[r][0]}: segment {r} = {B[r].tolist()} refers to a point outside 0..{len(P) - 1} (truncated?)")
    attr = np.concatenate([P[:, :4], P[:, 4:7] / 255.0], axis=1)  # x y z r R G B -> colour 0..1
    b0, b1, b2, b3 = (attr[B[:, i]] for i in range(4))
    t0, t1 = 3.0 * (b1 - b0), 3.0 * (b3 - b2)
    # One node per (point, tangent) pair: consecutive segments share it iff their tangents agree
    # (to rounding of the text: relative 1e-9 of the largest tangent at that point).
    nodes, at_point = [], {}

    def node(point, tangent):
        for idx in at_point.setdefault(int(point), []):
            other = nodes[idx][1]
            if np.allclose(other, tangent, rtol=1e-9, atol=1e-9 * max(np.abs(other).max(), np.abs(tangent).max(), 1e-300)):
                return idx
        at_point[int(point)].append(len(nodes))
        nodes.append((attr[point], tangent))
        return len(nodes) - 1

    segs = np.array([[node(B[k, 0], t0[k]), node(B[k, 3], t1[k])] for k in range(len(B))], np.int64)
    val = np.array([v for v, _ in nodes])
    tan = np.array([t for _, t in nodes])
    try:
        return Tubes.from_arrays(val[:, :3], val[:, 3], tan[:, :3], tan[:, 3], segs, val[:, 4:7], tan[:, 4:7], dtype=dtype or np.float32)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc


def save_bezdat(path, tubes: Tubes) -> None:
    """Write tubes as `.bezdat` (4 PT records per node pair: b0, b1, b2, b3 with the end
    points shared between consecutive segments of a chain), atomically."""
    pos = np.asarray(tubes.position, np.float64)
    rad = np.asarray(tubes.radius, np.float64)[:, None]
    tan = np.asarray(tubes.tangent, np.float64)
    rtan = np.asarray(tubes.radius_tangent, np.float64)[:, None]
    if tubes.color is None:
        col, ctan = np.ones_like(pos), np.zeros_like(pos)
    else:
        col, ctan = np.asarray(tubes.color, np.float64), np.asarray(tubes.color_tangent, np.float64)
    a = np.concatenate([pos, rad, col * 255.0], axis=1)
    d = np.concatenate([tan, rtan, ctan * 255.0], axis=1)
    seg = np.asarray(tubes.segments)
    rows, bc, end_of = [], [], {}
    for i, j in seg:
        i, j = int(i), int(j)
        if i not in end_of:
            end_of[i] = len(rows)
            rows.append(a[i])
        k1 = len(rows)
        rows.append(a[i] + d[i] / 3.0)
        rows.append(a[j] - d[j] / 3.0)
        if j not in end_of:
            end_of[j] = len(rows)
            rows.append(a[j])
        bc.append((end_of[i], k1, k1 + 1, end_of[j]))
    with atomic_write(path, "w") as fh:
        fh.write(BEZDAT_HEADER + "\n")
        for r in rows:
            fh.write("PT " + " ".join(repr(float(v)) for v in r) + "\n")
        for q in bc:
            fh.write("BC " + " ".join(str(v) for v in q) + "\n")


# ---------------------------------------------------------------- registries


def _polylines_to_tubes(reader):
    def load_as_tubes(path, dtype=None) -> Tubes:
        return reader(path).to_tubes(dtype=dtype)

    load_as_tubes.__doc__ = f"Tubes (Catmull-Rom through every point) from `{reader.__name__}`."
    return load_as_tubes


#: Loaders by lower-case file extension; other modules register more formats here.
LOADERS = {
    ".npz": load_npz,
    ".bezdat": load_bezdat,
    ".csv": _polylines_to_tubes(load_csv_polylines),
    ".trk": load_streamline_tubes,
    ".tck": load_streamline_tubes,
}

def _save_mesh(path, tubes: Tubes, chord_error: float | None = None) -> None:
    from .mesh import save_mesh

    save_mesh(path, tubes, chord_error)


#: Tube writers by extension (meshes: `tubejax.mesh`).
SAVERS = {".npz": save_tubes_npz, ".bezdat": save_bezdat, ".trk": save_tubes_streamlines, ".tck": save_tubes_streamlines, ".ply": _save_mesh, ".obj": _save_mesh, ".vtp": _save_mesh}
#: The `save` options each writer takes.
SAVE_OPTIONS = {".trk": ("step", "chord_error"), ".tck": ("step", "chord_error"), ".ply": ("chord_error",), ".obj": ("chord_error",), ".vtp": ("chord_error",)}

#: Polyline readers by extension; tube formats give their node chains (`polylines_from_tubes`).
POLYLINE_LOADERS = {
    ".csv": load_csv_polylines,
    ".trk": load_streamlines,
    ".tck": load_streamlines,
    ".npz": lambda path: polylines_from_tubes(load_npz(path, dtype=np.float64)),
    ".bezdat": lambda path: polylines_from_tubes(load_bezdat(path, dtype=np.float64)),
}

#: Polyline writers by extension.
POLYLINE_SAVERS = {".csv": save_csv_polylines, ".trk": save_streamlines, ".tck": save_streamlines}


def _dispatch(path, table, what):
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in table:
        raise ValueError(f"{path}: unknown {what} file extension {ext!r}; known: {', '.join(sorted(table))}")
    return path, table[ext]


def load(path, dtype=None) -> Tubes:
    """Read a tube set; the format is chosen by the file's extension (see `LOADERS`)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such tube file: {path}")
    path, fn = _dispatch(path, LOADERS, "tube")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty file")
    return fn(path, dtype=dtype)


def load_polylines(path) -> Polylines:
    """Read polylines (the fitter's input); see `POLYLINE_LOADERS`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such polyline file: {path}")
    path, fn = _dispatch(path, POLYLINE_LOADERS, "polyline")
    _check_nonempty(path)
    return fn(path)


def save_polylines(path, polylines: Polylines) -> None:
    """Write polylines; see `POLYLINE_SAVERS`."""
    path, fn = _dispatch(path, POLYLINE_SAVERS, "polyline")
    fn(path, polylines)
