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

Other formats (`load` picks by extension through `LOADERS`, `save` through `SAVERS`;
`load_polylines` / `save_polylines` read and write the raw polylines that fitting takes):

- ``.csv`` polylines, one point per row, a header row naming the columns. Required
  ``tube`` (integer id), ``x``, ``y``, ``z``; optional ``radius`` (>= 0) and ``value``
  (any scalar, e.g. speed or FA; coloured through viridis over the file's range when
  loaded as tubes). Columns in any order; lines starting with ``#`` are comments. The
  rows of one tube are contiguous and in curve order. Loaded as tubes: Catmull-Rom
  through every point.
- ``.trk`` (TrackVis) and ``.tck`` (MRtrix) streamlines through nibabel, in RAS+ mm.
  A per-point scalar named ``radius`` (and ``value``) in a ``.trk`` is used; ``.tck`` has
  no per-point data. Without radius: `DEFAULT_RADIUS_FRACTION` of the bounding-box
  diagonal.
- ``.bezdat`` (OnTubeVis): a ``BezDatA 1.0`` header line, then ``PT x y z r R G B``
  lines (points; colour channels 0..255) and ``BC i0 i1 i2 i3`` lines (one cubic Bezier
  segment by point index). Hermite tangents are ``3 (b1 - b0)`` and ``3 (b3 - b2)``; a
  point shared by consecutive segments with equal tangents is one node, otherwise it is
  duplicated (a corner). Written back exactly (Hermite and cubic Bezier are one form).

Errors (all `ValueError` naming the file, `FileNotFoundError` for a missing file): empty
file, no points, a polyline with fewer than two points, NaN or inf values, negative radii,
unknown extension, truncated or malformed content (with the row / line where known).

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
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ._model import Tubes
from ._polylines import DEFAULT_RADIUS_FRACTION, Polylines, polylines_from_tubes

NPZ_KEYS = ("position", "radius", "tangent", "radius_tangent", "segments", "color", "color_tangent")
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


def save(path, tubes: Tubes) -> None:
    """Write `tubes` to `path` (atomically); the format is chosen by extension (see `SAVERS`)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in SAVERS:
        raise ValueError(f"cannot save {path}: unknown tube file extension {ext!r}; writable: {', '.join(sorted(SAVERS))}")
    SAVERS[ext](path, tubes)


def save_tubes_npz(path, tubes: Tubes) -> None:
    """The native `.npz` layout."""
    arrays = {k: np.asarray(getattr(tubes, k)) for k in NPZ_KEYS if getattr(tubes, k) is not None}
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
CSV_OPTIONAL = ("radius", "value")


def load_csv_polylines(path) -> Polylines:
    """Polylines from a CSV file (columns documented in the module docstring)."""
    path = Path(path)
    _check_nonempty(path)
    with open(path, newline="") as fh:
        lines = fh.read().splitlines()
    body = [(n + 1, ln) for n, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise ValueError(f"{path}: no header row and no points (only comments or blank lines)")
    header_line, header = body[0][0], [h.strip().lower() for h in body[0][1].split(",")]
    missing = [c for c in CSV_REQUIRED if c not in header]
    unknown = [c for c in header if c not in CSV_REQUIRED + CSV_OPTIONAL]
    if missing or unknown:
        raise ValueError(
            f"{path}: line {header_line}: header {header} "
            + (f"lacks column(s) {', '.join(missing)}" if missing else f"has unknown column(s) {', '.join(unknown)}")
            + f"; expected {', '.join(CSV_REQUIRED)} and optionally {', '.join(CSV_OPTIONAL)}"
        )
    if len(set(header)) != len(header):
        raise ValueError(f"{path}: line {header_line}: repeated column names in header {header}")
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
    val = tuple(col["value"][s] for s in sl) if "value" in col else None
    return _wrap(path, Polylines, tuple(pts[s] for s in sl), rad, val)


def save_csv_polylines(path, polylines: Polylines) -> None:
    """Write polylines as CSV (`tube,x,y,z[,radius][,value]`, 17 significant digits), atomically."""
    cols = ["tube", "x", "y", "z"] + [c for c in CSV_OPTIONAL if getattr(polylines, c) is not None]
    parts = []
    for k, p in enumerate(polylines.points):
        block = [np.full((len(p), 1), k, np.float64), p]
        block += [getattr(polylines, c)[k][:, None] for c in cols[4:]]
        parts.append(np.concatenate(block, axis=1))
    data = np.concatenate(parts)
    with atomic_write(path, "w") as fh:
        fh.write(",".join(cols) + "\n")
        for row in data:
            fh.write(f"{int(row[0])}," + ",".join(repr(float(v)) for v in row[1:]) + "\n")


# ---------------------------------------------------------------- .trk / .tck (nibabel)


def load_streamlines(path) -> Polylines:
    """Polylines from a TrackVis `.trk` or MRtrix `.tck` file (RAS+ mm, through nibabel)."""
    import nibabel as nib

    path = Path(path)
    _check_nonempty(path)
    try:
        obj = nib.streamlines.load(str(path), lazy_load=False)
    except Exception as exc:  # nibabel raises many types (HeaderError, DataError, TypeError) on bad bytes
        raise ValueError(f"{path}: truncated or unreadable {path.suffix} file ({type(exc).__name__}: {exc})") from exc
    sl = [np.asarray(s, np.float64) for s in obj.streamlines]
    expected = obj.header.get("nb_streamlines")
    if expected is not None and int(expected) > 0 and int(expected) != len(sl):
        raise ValueError(f"{path}: header announces {int(expected)} streamlines, file holds {len(sl)} (truncated?)")
    if not sl:
        raise ValueError(f"{path}: no streamlines")
    dpp = obj.tractogram.data_per_point
    extra = {}
    for name in ("radius", "value"):
        if name in dpp:
            extra[name] = tuple(np.asarray(a, np.float64).reshape(-1) for a in dpp[name])
    for k, s in enumerate(sl):
        if len(s) < 2:
            raise ValueError(f"{path}: streamline {k} has {len(s)} point(s); a tube needs at least 2")
    return _wrap(path, Polylines, tuple(sl), extra.get("radius"), extra.get("value"))


def save_streamlines(path, polylines: Polylines) -> None:
    """Write `.trk` (with `radius` / `value` as per-point scalars when present) or `.tck`
    (points only), identity affine, atomically."""
    import nibabel as nib
    from nibabel.streamlines import Tractogram

    path = Path(path)
    ext = path.suffix.lower()
    dpp = {}
    if ext == ".trk":
        for name in ("radius", "value"):
            arrs = getattr(polylines, name)
            if arrs is not None:
                dpp[name] = [np.asarray(a, np.float32)[:, None] for a in arrs]
    tract = Tractogram([np.asarray(p, np.float32) for p in polylines.points], data_per_point=dpp, affine_to_rasmm=np.eye(4))
    fmt = nib.streamlines.TrkFile if ext == ".trk" else nib.streamlines.TckFile
    with atomic_write(path) as fh:
        fmt(tract).save(fh)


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
    ".trk": _polylines_to_tubes(load_streamlines),
    ".tck": _polylines_to_tubes(load_streamlines),
}

#: Tube writers by extension.
SAVERS = {".npz": save_tubes_npz, ".bezdat": save_bezdat}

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
