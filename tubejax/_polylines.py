"""Polylines: the raw input of fitting (streamlines, fibre tracts, trajectories).

A `Polylines` holds one `(K, 3)` point array per tube, optionally one `(K,)` radius per
point and any number of named per-point scalars (`scalars`: name -> one `(K,)` array per
polyline, e.g. ``fa`` from a `.trk`; ``value`` is the one the colouring uses), plus the
spatial `header` of the file it came from. It is a plain host-side container (ragged,
numpy, float64); the fitter pads and batches it for JAX. Construction validates: at least
one polyline, every polyline `(K, 3)` with K >= 2, every scalar with one number per point,
all values finite, radii >= 0, scalar names not reserved (`tubejax._model.RESERVED_NAMES`).

`resample(tubes, step=...)` goes the other way: the tubes' chains as polylines, every node
kept and points in between at most `step` apart along the curve (or close enough for a
chord error), with radius and scalars evaluated on their splines.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ._header import Header
from ._model import Tubes, check_value_names

#: Radius given to polylines that carry none (trk without a radius scalar, tck, CSV
#: without a radius column): this fraction of the diagonal of the set's bounding box.
DEFAULT_RADIUS_FRACTION = 0.002

#: Default chord error of a resampled curve or a mesh: this fraction of the median radius.
CHORD_FRACTION = 0.05

#: Most intervals a segment is cut into when resampling for a chord error.
MAX_INTERVALS = 4096


def _check_finite(name: str, k: int, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1))[0])
        raise ValueError(f"{name} of polyline {k}, point {i} is not finite (NaN or inf): {a[i]}")


@dataclass(frozen=True, init=False, eq=False)
class Polylines:
    """Ragged polylines: `points[k] (K_k, 3)`, optional `radius[k] (K_k,)`, named scalars
    `scalars[name][k] (K_k,)`, optional `header`.

    `Polylines(points, radius, value)` is the short form for one scalar named ``value``;
    `scalars=` gives any number by name (in order). `radius` and each scalar are either
    absent or given for every polyline.
    """

    points: tuple
    radius: tuple | None = None
    scalars: Mapping[str, tuple] = field(default_factory=dict)
    header: Header | None = None

    def __init__(self, points, radius=None, value=None, *, scalars=None, header=None):
        pts = tuple(np.asarray(p, dtype=np.float64) for p in points)
        if len(pts) == 0:
            raise ValueError("no polylines given (empty set)")
        for k, p in enumerate(pts):
            if p.ndim != 2 or p.shape[1] != 3:
                raise ValueError(f"polyline {k} must have shape (K, 3), got {p.shape}")
            if p.shape[0] < 2:
                raise ValueError(f"polyline {k} has {p.shape[0]} point(s); a tube needs at least 2")
            _check_finite("position", k, p)
        named = dict(scalars or {})
        if value is not None:
            if "value" in named:
                raise ValueError("scalar 'value' given twice (as value and in scalars)")
            named = {"value": value, **named}
        check_value_names(named)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "radius", None if radius is None else self._per_point("radius", radius))
        object.__setattr__(self, "scalars", {name: self._per_point(name, arrs) for name, arrs in named.items()})
        if header is not None and not isinstance(header, Header):
            raise ValueError(f"header must be a tubejax Header, got {type(header).__name__}")
        object.__setattr__(self, "header", header)

    def _per_point(self, name: str, arrs) -> tuple:
        arrs = tuple(np.asarray(a, dtype=np.float64) for a in arrs)
        if len(arrs) != len(self.points):
            raise ValueError(f"{len(arrs)} {name} arrays for {len(self.points)} polylines")
        for k, (a, p) in enumerate(zip(arrs, self.points)):
            if a.shape != (p.shape[0],):
                raise ValueError(f"{name} of polyline {k} has shape {a.shape}, expected ({p.shape[0]},) (mismatched lengths)")
            _check_finite(name, k, a[:, None])
            if name == "radius" and (a < 0).any():
                i = int(np.flatnonzero(a < 0)[0])
                raise ValueError(f"radius of polyline {k}, point {i} is negative: {a[i]}")
        return arrs

    def __len__(self) -> int:
        return len(self.points)

    @property
    def value(self) -> tuple | None:
        """The scalar named ``value`` (the one `colors` maps), or None."""
        return self.scalars.get("value")

    @property
    def scalar_names(self) -> tuple[str, ...]:
        return tuple(self.scalars)

    @property
    def counts(self) -> np.ndarray:
        """Points per polyline, `(T,)`."""
        return np.array([len(p) for p in self.points], dtype=np.int64)

    @property
    def num_points(self) -> int:
        return int(self.counts.sum())

    def scalar_table(self) -> tuple | None:
        """Per polyline the `(K, S)` table of all scalars (columns in `scalar_names` order),
        None without scalars."""
        if not self.scalars:
            return None
        return tuple(np.stack([self.scalars[n][k] for n in self.scalars], axis=1) for k in range(len(self)))

    def arc_length(self) -> float:
        """Total length of all polylines (sum of their point-to-point steps)."""
        return float(sum(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in self.points))

    def default_radius(self) -> float:
        """`DEFAULT_RADIUS_FRACTION` of the bounding-box diagonal (1.0 for a single point cloud of size 0)."""
        allp = np.concatenate(self.points)
        diag = float(np.linalg.norm(allp.max(0) - allp.min(0)))
        return DEFAULT_RADIUS_FRACTION * diag if diag > 0 else 1.0

    def radii(self) -> tuple:
        """The radius per point, or the default radius where the set has none."""
        if self.radius is not None:
            return self.radius
        r = self.default_radius()
        return tuple(np.full(len(p), r) for p in self.points)

    def colors(self, cmap: str = "viridis", vmin: float | None = None, vmax: float | None = None) -> tuple | None:
        """Per-point RGB in [0, 1] from `value` through a matplotlib colormap, normalised over
        [vmin, vmax] (default: the set's range); None when the set has no values."""
        if self.value is None:
            return None
        import matplotlib

        allv = np.concatenate(self.value)
        lo = float(allv.min()) if vmin is None else float(vmin)
        hi = float(allv.max()) if vmax is None else float(vmax)
        scale = 1.0 / (hi - lo) if hi > lo else 0.0
        cm = matplotlib.colormaps[cmap]
        return tuple(np.asarray(cm(np.clip((v - lo) * scale, 0, 1)))[:, :3] for v in self.value)

    def to_tubes(self, dtype=None) -> Tubes:
        """Catmull-Rom through every point (no reduction): radius, scalars (as `values`) and
        header kept; colour from `value` if present."""
        return Tubes.from_polylines(self.points, self.radii(), self.colors(), values=self.scalar_table(), value_names=self.scalar_names, header=self.header, dtype=dtype or np.float32)

    def subset(self, index: Sequence[int]) -> "Polylines":
        """The polylines at `index`, in that order (their arrays shared, not copied), header
        kept. Not validated again: every part of a valid set is valid (the fitter takes
        subsets of every chunk; validating them again cost 5% of a fit)."""
        index = list(index)
        if not index:
            raise ValueError("no polylines given (empty set)")
        pick = lambda xs: None if xs is None else tuple(xs[i] for i in index)  # noqa: E731
        out = object.__new__(type(self))
        for name, value in (("points", pick(self.points)), ("radius", pick(self.radius)), ("scalars", {n: pick(a) for n, a in self.scalars.items()}), ("header", self.header)):
            object.__setattr__(out, name, value)
        return out


# ---------------------------------------------------------------- tubes -> polylines


def chains(tubes: Tubes) -> list[np.ndarray]:
    """The tubes' segments grouped into chains (arrays of segment indices, in order): a
    chain continues while segment k starts at the node where segment k-1 ended."""
    seg = np.asarray(tubes.segments)
    cut = np.flatnonzero(seg[1:, 0] != seg[:-1, 1]) + 1
    return np.split(np.arange(len(seg)), cut)


def _hermite(v0, d0, v1, d1, t):
    """Cubic Hermite values at `t (P,)` for per-point ends `(P, ...)`."""
    from .reference import hermite

    return hermite(v0, d0, v1, d1, t[:, None])[:, 0]


def _node_pairs(tubes: Tubes, name_value: str, name_tangent: str, seg: np.ndarray):
    v = np.asarray(getattr(tubes, name_value), np.float64)
    d = np.asarray(getattr(tubes, name_tangent), np.float64)
    i, j = seg[:, 0], seg[:, 1]
    return v[i], d[i], v[j], d[j]


def evaluate(tubes: Tubes, segment: np.ndarray, t: np.ndarray) -> dict:
    """Position `(P,3)`, radius `(P,)`, colour `(P,3)` (or None) and values `(P,K)` (or None)
    of `tubes` at segments `segment (P,)` and parameters `t (P,)` (float64)."""
    seg = np.asarray(tubes.segments)[segment]
    out = {"position": _hermite(*_node_pairs(tubes, "position", "tangent", seg), t), "radius": _hermite(*_node_pairs(tubes, "radius", "radius_tangent", seg), t)}
    for name, tangent in (("color", "color_tangent"), ("values", "value_tangent")):
        out[name] = None if getattr(tubes, name) is None else _hermite(*_node_pairs(tubes, name, tangent, seg), t)
    return out


def _arc_table(tubes: Tubes, segs: np.ndarray, samples: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Sample parameters `ts (samples + 1,)` and the arc length from t = 0 at each of them,
    `(len(segs), samples + 1)`, by chords between the samples."""
    ts = np.linspace(0.0, 1.0, samples + 1)
    pos = evaluate(tubes, np.repeat(segs, samples + 1), np.tile(ts, len(segs)))["position"].reshape(len(segs), samples + 1, 3)
    steps = np.linalg.norm(np.diff(pos, axis=1), axis=2)
    return ts, np.concatenate([np.zeros((len(segs), 1)), np.cumsum(steps, axis=1)], axis=1)


def _arc_params(tubes: Tubes, segs: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameters cutting each segment `segs[k]` into `n[k]` pieces of equal arc length:
    `(segment per point, t per point)`, each segment's t = 0 first, its t = 1 left out."""
    ts, arc = _arc_table(tubes, segs)
    owner = np.repeat(np.arange(len(segs)), n)
    frac = (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    target = frac * arc[owner, -1]
    # The sample interval holding each target (rows stacked end to end), then linear interpolation.
    offset = np.cumsum(np.r_[0.0, arc[:-1, -1] + 1.0])[:, None]
    idx = np.searchsorted((arc + offset).ravel(), target + offset[owner, 0], side="right") - 1 - owner * arc.shape[1]
    idx = np.clip(idx, 0, len(ts) - 2)
    a0, a1 = arc[owner, idx], arc[owner, idx + 1]
    w = np.where(a1 > a0, (target - a0) / np.where(a1 > a0, a1 - a0, 1.0), 0.0)
    t = np.where(frac == 0, 0.0, ts[idx] + w * (ts[idx + 1] - ts[idx]))
    return segs[owner], t


def intervals_for_chord(tubes: Tubes, chord_error: float) -> np.ndarray:
    """Intervals per segment (a power of two, at most `MAX_INTERVALS`) so that the polyline
    through equal-arc-length points is within `chord_error` of the centre curve at every
    interval's midpoint."""
    n = np.ones(tubes.num_segments, np.int64)
    todo = np.arange(tubes.num_segments)
    while len(todo):
        s, t = _arc_params(tubes, todo, 2 * n[todo])  # the points and the midpoints between them
        p = evaluate(tubes, s, t)["position"]
        local = np.arange(len(s)) - np.repeat(np.cumsum(2 * n[todo]) - 2 * n[todo], 2 * n[todo])
        last = local == np.repeat(2 * n[todo] - 1, 2 * n[todo])
        after = np.roll(p, -1, axis=0)
        after[last] = evaluate(tubes, s[last], np.ones(int(last.sum())))["position"]
        mid = np.flatnonzero(local % 2 == 1)
        dev = np.linalg.norm(p[mid] - 0.5 * (p[mid - 1] + after[mid]), axis=1)
        err = np.zeros(len(todo))
        np.maximum.at(err, np.repeat(np.arange(len(todo)), n[todo]), dev)
        bad = (err > chord_error) & (n[todo] < MAX_INTERVALS)
        n[todo[bad]] *= 2
        todo = todo[bad]
    return n


def resample(tubes: Tubes, step: float | None = None, chord_error: float | None = None) -> tuple[Polylines, tuple]:
    """The tubes' chains as polylines: every node kept, each segment cut into pieces of
    equal arc length, at most `step` long (or, without `step`, as many as `chord_error`
    asks: default `CHORD_FRACTION` of the median radius; `intervals_for_chord`). Radius and
    scalars are their splines' values at the points. Returns the polylines and, per
    polyline, the `(K, 2)` array of (segment, t) each point was evaluated at."""
    if step is not None and not (np.isfinite(step) and step > 0):
        raise ValueError(f"step must be a positive number, got {step}")
    m = tubes.num_segments
    if step is not None:
        n = np.clip(np.ceil(_arc_length(tubes) / step), 1, None).astype(np.int64)
    else:
        if chord_error is None:
            chord_error = CHORD_FRACTION * float(np.median(np.asarray(tubes.radius)))
        if not (np.isfinite(chord_error) and chord_error > 0):
            raise ValueError(f"chord error must be a positive number, got {chord_error}")
        n = intervals_for_chord(tubes, chord_error)
    seg_of, t = _arc_params(tubes, np.arange(m), n)
    pieces = []
    start = np.r_[0, np.cumsum(n)]
    for c in chains(tubes):
        rows = np.arange(start[c[0]], start[c[-1] + 1])
        pieces.append((np.r_[seg_of[rows], c[-1]], np.r_[t[rows], 1.0]))
    allseg = np.concatenate([s for s, _ in pieces])
    allt = np.concatenate([u for _, u in pieces])
    ev = evaluate(tubes, allseg, allt)
    cut = np.cumsum([len(s) for s, _ in pieces])[:-1]
    split = lambda a: tuple(np.split(a, cut))  # noqa: E731
    scalars = {} if ev["values"] is None else {name: split(ev["values"][:, k]) for k, name in enumerate(tubes.value_names)}
    polylines = Polylines(split(ev["position"]), split(np.maximum(ev["radius"], 0.0)), scalars=scalars, header=tubes.header)
    return polylines, tuple(np.stack([s, u], axis=1) for s, u in pieces)


def _arc_length(tubes: Tubes) -> np.ndarray:
    """Arc length of every segment."""
    return _arc_table(tubes, np.arange(tubes.num_segments))[1][:, -1]


def polylines_from_tubes(tubes: Tubes) -> Polylines:
    """The node chains of a tube set as polylines (node positions, radii and values;
    tangents dropped; see `chains`). Colours are not carried (polylines hold scalars)."""
    seg = np.asarray(tubes.segments)
    pos = np.asarray(tubes.position, np.float64)
    rad = np.asarray(tubes.radius, np.float64)
    nodes = [np.r_[seg[c, 0], seg[c[-1], 1]] for c in chains(tubes)]
    scalars = {}
    if tubes.values is not None:
        vals = np.asarray(tubes.values, np.float64)
        scalars = {name: tuple(vals[c, k] for c in nodes) for k, name in enumerate(tubes.value_names)}
    return Polylines(tuple(pos[c] for c in nodes), tuple(rad[c] for c in nodes), scalars=scalars, header=tubes.header)
