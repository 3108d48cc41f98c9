"""Polylines: the raw input of fitting (streamlines, fibre tracts, trajectories).

A `Polylines` holds one `(K, 3)` point array per tube, optionally one `(K,)` radius and
one `(K,)` scalar value per point. It is a plain host-side container (ragged, numpy,
float64); the fitter pads and batches it for JAX. Construction validates: at least one
polyline, every polyline `(K, 3)` with K >= 2, all values finite, radii >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ._model import Tubes, catmull_rom_tangents

#: Radius given to polylines that carry none (trk without a radius scalar, tck, CSV
#: without a radius column): this fraction of the diagonal of the set's bounding box.
DEFAULT_RADIUS_FRACTION = 0.002


def _check_finite(name: str, k: int, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1))[0])
        raise ValueError(f"{name} of polyline {k}, point {i} is not finite (NaN or inf): {a[i]}")


@dataclass(frozen=True)
class Polylines:
    """Ragged polylines: `points[k] (K_k, 3)`, optional `radius[k] (K_k,)`, `value[k] (K_k,)`.

    `radius` and `value` are either None or given for every polyline.
    """

    points: tuple
    radius: tuple | None = None
    value: tuple | None = None

    def __post_init__(self):
        pts = tuple(np.asarray(p, dtype=np.float64) for p in self.points)
        if len(pts) == 0:
            raise ValueError("no polylines given (empty set)")
        for k, p in enumerate(pts):
            if p.ndim != 2 or p.shape[1] != 3:
                raise ValueError(f"polyline {k} must have shape (K, 3), got {p.shape}")
            if p.shape[0] < 2:
                raise ValueError(f"polyline {k} has {p.shape[0]} point(s); a tube needs at least 2")
            _check_finite("position", k, p)
        object.__setattr__(self, "points", pts)
        for name in ("radius", "value"):
            arrs = getattr(self, name)
            if arrs is None:
                continue
            arrs = tuple(np.asarray(a, dtype=np.float64) for a in arrs)
            if len(arrs) != len(pts):
                raise ValueError(f"{len(arrs)} {name} arrays for {len(pts)} polylines")
            for k, (a, p) in enumerate(zip(arrs, pts)):
                if a.shape != (p.shape[0],):
                    raise ValueError(f"{name} of polyline {k} has shape {a.shape}, expected ({p.shape[0]},)")
                _check_finite(name, k, a[:, None])
                if name == "radius" and (a < 0).any():
                    i = int(np.flatnonzero(a < 0)[0])
                    raise ValueError(f"radius of polyline {k}, point {i} is negative: {a[i]}")
            object.__setattr__(self, name, arrs)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def counts(self) -> np.ndarray:
        """Points per polyline, `(T,)`."""
        return np.array([len(p) for p in self.points], dtype=np.int64)

    @property
    def num_points(self) -> int:
        return int(self.counts.sum())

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
        """Catmull-Rom through every point (no reduction); colour from `value` if present.

        (Built here rather than by `Tubes.from_polylines`, whose `np.ndim(radius)` check
        fails on a list of radius arrays of different lengths.)
        """
        radii, colors = self.radii(), self.colors()
        cat = np.concatenate
        tan = cat([catmull_rom_tangents(p) for p in self.points])
        rtan = cat([catmull_rom_tangents(r[:, None])[:, 0] for r in radii])
        starts = np.cumsum(np.r_[0, self.counts[:-1]])
        seg = cat([np.stack([s + np.arange(k - 1), s + np.arange(1, k)], axis=1) for s, k in zip(starts, self.counts)])
        col = None if colors is None else cat(colors)
        ctan = None if colors is None else cat([catmull_rom_tangents(c) for c in colors])
        return Tubes.from_arrays(cat(self.points), cat(radii), tan, rtan, seg, col, ctan, dtype=dtype or np.float32)

    def subset(self, index: Sequence[int]) -> "Polylines":
        index = list(index)
        pick = lambda xs: None if xs is None else tuple(xs[i] for i in index)  # noqa: E731
        return Polylines(pick(self.points), pick(self.radius), pick(self.value))


def polylines_from_tubes(tubes: Tubes) -> Polylines:
    """The node chains of a tube set as polylines (node positions and radii; tangents dropped).

    A chain continues while segment k starts at the node where segment k-1 ended; any other
    segment starts a new polyline. Colours are not carried (polylines hold a scalar value).
    """
    seg = np.asarray(tubes.segments)
    pos = np.asarray(tubes.position, np.float64)
    rad = np.asarray(tubes.radius, np.float64)
    chains, current = [], [int(seg[0, 0]), int(seg[0, 1])]
    for a, b in seg[1:]:
        if int(a) == current[-1]:
            current.append(int(b))
        else:
            chains.append(current)
            current = [int(a), int(b)]
    chains.append(current)
    return Polylines(tuple(pos[c] for c in chains), tuple(rad[c] for c in chains))
