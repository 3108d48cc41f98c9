"""The tube model: the paper's vertex buffer (nodes) plus index buffer (segments).

There is no notion of an individual tube: tubes form from segments that share nodes.
Sharp corners are duplicated nodes with different tangents; a bifurcation is a node
used by more than two segments.
"""

from __future__ import annotations

from typing import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int


class Tubes(eqx.Module):
    """A set of Hermite spline tube segments.

    Per node: `position (N,3)`, `radius (N,)`, `tangent (N,3)` (dp/dt), `radius_tangent (N,)`
    (dr/dt), optional `color (N,3)` with `color_tangent (N,3)`. Per segment: `segments (M,2)`
    node index pairs (i, j); the segment's curve runs from node i at t=0 to node j at t=1.

    Build with `Tubes.from_arrays` or `Tubes.from_polylines`, which validate; the plain
    constructor does not (so the class stays a cheap pytree under `jit`).
    """

    position: Float[Array, "N 3"]
    radius: Float[Array, " N"]
    tangent: Float[Array, "N 3"]
    radius_tangent: Float[Array, " N"]
    segments: Int[Array, "M 2"]
    color: Float[Array, "N 3"] | None = None
    color_tangent: Float[Array, "N 3"] | None = None

    @property
    def num_nodes(self) -> int:
        return int(self.position.shape[0])

    @property
    def num_segments(self) -> int:
        return int(self.segments.shape[0])

    @classmethod
    def from_arrays(
        cls,
        position,
        radius,
        tangent,
        radius_tangent=None,
        segments=None,
        color=None,
        color_tangent=None,
        *,
        dtype=None,
    ) -> "Tubes":
        """Validated tubes from array-likes.

        `radius` may be a scalar (same radius everywhere); `radius_tangent` defaults to 0;
        `segments` defaults to one chain 0-1-2-...; `color_tangent` defaults to 0 when
        `color` is given.
        """
        position = np.asarray(position, dtype=dtype or np.float32)
        dtype = position.dtype
        if position.ndim != 2 or position.shape[1] != 3:
            raise ValueError(f"position must have shape (N, 3), got {position.shape}")
        n = position.shape[0]
        radius = np.broadcast_to(np.asarray(radius, dtype), (n,)).copy() if np.ndim(radius) == 0 else np.asarray(radius, dtype)
        tangent = np.asarray(tangent, dtype)
        radius_tangent = np.zeros(n, dtype) if radius_tangent is None else np.asarray(radius_tangent, dtype)
        if segments is None:
            segments = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1) if n > 1 else np.zeros((0, 2))
        segments = np.asarray(segments)
        if color is not None:
            color = np.asarray(color, dtype)
            color_tangent = np.zeros_like(color) if color_tangent is None else np.asarray(color_tangent, dtype)
        elif color_tangent is not None:
            raise ValueError("color_tangent given without color")
        validate_arrays(position, radius, tangent, radius_tangent, segments, color, color_tangent)
        return cls(
            position=jnp.asarray(position),
            radius=jnp.asarray(radius),
            tangent=jnp.asarray(tangent),
            radius_tangent=jnp.asarray(radius_tangent),
            segments=jnp.asarray(segments.astype(np.int32)),
            color=None if color is None else jnp.asarray(color),
            color_tangent=None if color_tangent is None else jnp.asarray(color_tangent),
        )

    @classmethod
    def from_polylines(
        cls,
        polylines: Sequence,
        radius=1.0,
        color=None,
        *,
        dtype=None,
    ) -> "Tubes":
        """One tube per polyline, Catmull-Rom tangents at every point.

        `polylines` is a list of `(K,3)` point arrays (K >= 2). `radius` is a scalar, or one
        `(K,)` array per polyline; `color` is None or one `(K,3)` array per polyline. Radius
        and colour get Catmull-Rom tangents too, so every attribute is a C1 Hermite spline.
        """
        if len(polylines) == 0:
            raise ValueError("no polylines given (empty set)")
        dtype = dtype or np.float32
        pos, rad, tan, rtan, seg, col, ctan = [], [], [], [], [], [], []
        offset = 0
        for k, line in enumerate(polylines):
            p = np.asarray(line, dtype=np.float64)
            if p.ndim != 2 or p.shape[1] != 3:
                raise ValueError(f"polyline {k} must have shape (K, 3), got {p.shape}")
            if p.shape[0] < 2:
                raise ValueError(f"polyline {k} has {p.shape[0]} point(s); a tube needs at least 2")
            kk = p.shape[0]
            r = np.full(kk, float(radius), np.float64) if _is_scalar(radius) else np.asarray(radius[k], np.float64)
            if r.shape != (kk,):
                raise ValueError(f"radius of polyline {k} must have shape ({kk},), got {r.shape}")
            pos.append(p)
            rad.append(r)
            tan.append(catmull_rom_tangents(p))
            rtan.append(catmull_rom_tangents(r[:, None])[:, 0])
            if color is not None:
                c = np.asarray(color[k], np.float64)
                if c.shape != (kk, 3):
                    raise ValueError(f"color of polyline {k} must have shape ({kk}, 3), got {c.shape}")
                col.append(c)
                ctan.append(catmull_rom_tangents(c))
            idx = np.arange(offset, offset + kk)
            seg.append(np.stack([idx[:-1], idx[1:]], axis=1))
            offset += kk
        cat = lambda xs: np.concatenate(xs).astype(dtype)  # noqa: E731
        return cls.from_arrays(
            cat(pos),
            cat(rad),
            cat(tan),
            cat(rtan),
            np.concatenate(seg),
            cat(col) if color is not None else None,
            cat(ctan) if color is not None else None,
            dtype=dtype,
        )


def _is_scalar(x) -> bool:
    return np.isscalar(x) or (isinstance(x, np.ndarray) and x.ndim == 0)


def catmull_rom_tangents(points) -> np.ndarray:
    """Derivative per point of a uniform Catmull-Rom spline through `points (K,D)`.

    Interior: (p[k+1] - p[k-1]) / 2; ends: one-sided differences. With the curve parameter
    running 0..1 per segment this is dp/dt, so the Hermite segments interpolate the points.
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.empty_like(p)
    if p.shape[0] == 1:
        t[:] = 0.0
        return t
    t[1:-1] = 0.5 * (p[2:] - p[:-2])
    t[0] = p[1] - p[0]
    t[-1] = p[-1] - p[-2]
    return t


def _first_bad_row(bad: np.ndarray) -> int:
    return int(np.flatnonzero(bad.reshape(bad.shape[0], -1).any(axis=1))[0])


def validate_arrays(position, radius, tangent, radius_tangent, segments, color=None, color_tangent=None) -> None:
    """Raise `ValueError` naming the first offending node or segment index."""
    position = np.asarray(position)
    n = position.shape[0] if position.ndim >= 1 else 0
    if position.ndim != 2 or position.shape[1] != 3:
        raise ValueError(f"position must have shape (N, 3), got {position.shape}")
    if n == 0:
        raise ValueError("empty tube set: no nodes")
    shapes = {
        "radius": (np.asarray(radius), (n,)),
        "tangent": (np.asarray(tangent), (n, 3)),
        "radius_tangent": (np.asarray(radius_tangent), (n,)),
    }
    if color is not None:
        shapes["color"] = (np.asarray(color), (n, 3))
        shapes["color_tangent"] = (np.asarray(color_tangent), (n, 3))
    for name, (a, shape) in shapes.items():
        if a.shape != shape:
            raise ValueError(f"{name} has shape {a.shape}, expected {shape} to match {n} nodes (mismatched lengths)")
    for name, a in [("position", position)] + [(k, v[0]) for k, v in shapes.items()]:
        bad = ~np.isfinite(a)
        if bad.any():
            i = _first_bad_row(bad)
            raise ValueError(f"{name} of node {i} is not finite (NaN or inf): {a[i]}")
    r = np.asarray(radius)
    if (r < 0).any():
        i = int(np.flatnonzero(r < 0)[0])
        raise ValueError(f"radius of node {i} is negative: {r[i]}")
    s = np.asarray(segments)
    if s.ndim != 2 or s.shape[1] != 2:
        raise ValueError(f"segments must have shape (M, 2), got {s.shape}")
    if s.shape[0] == 0:
        raise ValueError("empty tube set: no segments")
    if not np.issubdtype(s.dtype, np.integer):
        if not np.all(np.isfinite(s)) or np.any(s != np.round(s)):
            raise ValueError("segments must hold integer node indices")
    out = (s < 0) | (s >= n)
    if out.any():
        k = _first_bad_row(out)
        raise ValueError(f"segment {k} = {s[k].tolist()} has a node index out of range [0, {n})")
    loop = s[:, 0] == s[:, 1]
    if loop.any():
        k = int(np.flatnonzero(loop)[0])
        raise ValueError(f"segment {k} goes from node {s[k, 0]} to itself")


def validate(tubes: Tubes) -> Tubes:
    """Check a `Tubes` (concrete arrays) and return it; see `validate_arrays`."""
    validate_arrays(
        tubes.position,
        tubes.radius,
        tubes.tangent,
        tubes.radius_tangent,
        tubes.segments,
        tubes.color,
        tubes.color_tangent,
    )
    return tubes
