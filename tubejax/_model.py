"""The tube model: the paper's vertex buffer (nodes) plus index buffer (segments).

There is no notion of an individual tube: tubes form from segments that share nodes.
Sharp corners are duplicated nodes with different tangents; a bifurcation is a node
used by more than two segments.

Optional per-node data: an RGB colour spline (`color`, `color_tangent`) and named scalar
splines (`values`, `value_tangent`, names in `value_names`: one Hermite spline per scalar,
e.g. FA or speed, kept from the input through fitting and saving). The spatial `header` of
the file the tubes came from (`tubejax._header.Header`) travels with them so that output
goes back into the input's space. Optional fields default to None (no pytree leaves); the
names and the header are static.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._header import Header

#: Scalar names that mean something else: the built-in per-point and per-node quantities
#: (CSV columns, the colouring's built-in scalars) and tubejax's own file extras.
RESERVED_NAMES = ("tube", "x", "y", "z", "radius")
RESERVED_PREFIX = "tubejax"


def check_value_names(names, count: int | None = None) -> tuple[str, ...]:
    """`names` as a tuple after checking them: non-empty strings without commas or control
    characters, unique, not reserved (`RESERVED_NAMES`, `RESERVED_PREFIX`), `count` of them."""
    names = tuple(names)
    if count is not None and len(names) != count:
        raise ValueError(f"{len(names)} value name(s) {list(names)} for {count} value column(s)")
    for name in names:
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise ValueError(f"value name {name!r} must be a non-empty string without surrounding spaces")
        if "," in name or any(ord(c) < 32 for c in name):
            raise ValueError(f"value name {name!r} must not hold commas or control characters")
        if name.lower() in RESERVED_NAMES or name.lower().startswith(RESERVED_PREFIX):
            raise ValueError(f"value name {name!r} is reserved ({', '.join(RESERVED_NAMES)} and names starting with {RESERVED_PREFIX!r} mean something else)")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"value name {dup!r} given more than once")
    return names


class Tubes(eqx.Module):
    """A set of Hermite spline tube segments.

    Per node: `position (N,3)`, `radius (N,)`, `tangent (N,3)` (dp/dt), `radius_tangent (N,)`
    (dr/dt), optional `color (N,3)` with `color_tangent (N,3)`, optional scalar splines
    `values (N,K)` with `value_tangent (N,K)` named by `value_names` (K names). Per segment:
    `segments (M,2)` node index pairs (i, j); the segment's curve runs from node i at t=0 to
    node j at t=1. `header`: the spatial header of the source file, or None.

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
    values: Float[Array, "N K"] | None = None
    value_tangent: Float[Array, "N K"] | None = None
    value_names: tuple[str, ...] = eqx.field(static=True, default=())
    header: Header | None = eqx.field(static=True, default=None)

    @property
    def num_nodes(self) -> int:
        return int(self.position.shape[0])

    def value(self, name: str) -> np.ndarray:
        """The per-node scalar `name` `(N,)` (a column of `values`), e.g. to colour by it."""
        if name not in self.value_names:
            known = ", ".join(self.value_names) if self.value_names else "none"
            raise ValueError(f"no per-node value named {name!r}; the tubes have: {known}")
        return np.asarray(self.values)[:, self.value_names.index(name)]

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
        values=None,
        value_tangent=None,
        value_names=None,
        header: Header | None = None,
        dtype=None,
    ) -> "Tubes":
        """Validated tubes from array-likes.

        `radius` may be a scalar (same radius everywhere); `radius_tangent` defaults to 0;
        `segments` defaults to one chain 0-1-2-...; `color_tangent` defaults to 0 when
        `color` is given. `values` is `(N, K)` with `value_names` (K names), or a mapping
        name -> `(N,)`; `value_tangent` (same layout) defaults to 0.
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
        values, value_tangent, value_names = _value_arrays(values, value_tangent, value_names, n, dtype)
        validate_arrays(position, radius, tangent, radius_tangent, segments, color, color_tangent, values=values, value_tangent=value_tangent, value_names=value_names)
        if header is not None and not isinstance(header, Header):
            raise ValueError(f"header must be a tubejax Header, got {type(header).__name__}")
        return cls(
            position=_on_device(position),
            radius=_on_device(radius),
            tangent=_on_device(tangent),
            radius_tangent=_on_device(radius_tangent),
            segments=_on_device(segments.astype(np.int32)),
            color=None if color is None else _on_device(color),
            color_tangent=None if color_tangent is None else _on_device(color_tangent),
            values=None if values is None else _on_device(values),
            value_tangent=None if values is None else _on_device(value_tangent),
            value_names=value_names,
            header=header,
        )

    @classmethod
    def from_polylines(
        cls,
        polylines: Sequence,
        radius=1.0,
        color=None,
        *,
        values=None,
        value_names=None,
        header: Header | None = None,
        dtype=None,
    ) -> "Tubes":
        """One tube per polyline, Catmull-Rom tangents at every point.

        `polylines` is a list of `(K,3)` point arrays (K >= 2). `radius` is a scalar, or one
        `(K,)` array per polyline; `color` is None or one `(K,3)` array per polyline;
        `values` is None or one `(K, V)` array per polyline with `value_names` (V names).
        Radius, colour and values get Catmull-Rom tangents too, so every attribute is a C1
        Hermite spline.
        """
        if len(polylines) == 0:
            raise ValueError("no polylines given (empty set)")
        dtype = dtype or np.float32
        names = None if values is None else check_value_names(value_names or ())
        attrs = {"radius": [], "color": [], "values": []}
        pos, seg, offset = [], [], 0
        for k, line in enumerate(polylines):
            p = np.asarray(line, dtype=np.float64)
            if p.ndim != 2 or p.shape[1] != 3:
                raise ValueError(f"polyline {k} must have shape (K, 3), got {p.shape}")
            if p.shape[0] < 2:
                raise ValueError(f"polyline {k} has {p.shape[0]} point(s); a tube needs at least 2")
            kk = p.shape[0]
            pos.append(p)
            attrs["radius"].append(np.full(kk, float(radius), np.float64) if _is_scalar(radius) else np.asarray(radius[k], np.float64))
            if color is not None:
                attrs["color"].append(np.asarray(color[k], np.float64))
            if values is not None:
                v = np.asarray(values[k], np.float64)
                attrs["values"].append(v[:, None] if v.ndim == 1 else v)
            for name, shape in (("radius", (kk,)), ("color", (kk, 3)), ("values", (kk, len(names or ())))):
                if attrs[name] and len(attrs[name]) == k + 1 and attrs[name][k].shape != shape:
                    raise ValueError(f"{name} of polyline {k} must have shape {shape}, got {attrs[name][k].shape} (mismatched lengths)")
            idx = np.arange(offset, offset + kk)
            seg.append(np.stack([idx[:-1], idx[1:]], axis=1))
            offset += kk

        def spline(name):
            if not attrs[name]:
                return None, None
            return np.concatenate(attrs[name]), np.concatenate([catmull_rom_tangents(a.reshape(len(a), -1)).reshape(a.shape) for a in attrs[name]])

        (rad, rtan), (col, ctan), (val, vtan) = spline("radius"), spline("color"), spline("values")
        tan = np.concatenate([catmull_rom_tangents(p) for p in pos])
        return cls.from_arrays(np.concatenate(pos), rad, tan, rtan, np.concatenate(seg), col, ctan, values=val, value_tangent=vtan, value_names=names, header=header, dtype=dtype)


def _on_device(a: np.ndarray) -> Array:
    """`a` as a JAX array of its own (the caller may change `a` afterwards).
    `jax.device_put`, not `jnp.asarray`: the latter compiles a conversion for every new
    array shape (about 40 ms each here), which a fit pays for every chunk and field."""
    return jax.device_put(np.array(a))  # a fresh copy: device_put may alias it on the CPU


def _value_arrays(values, value_tangent, value_names, n: int, dtype):
    """`(values (N,K), value_tangent (N,K), names)` from `from_arrays`' arguments (a mapping
    or an array with names); `(None, None, ())` without values."""
    if values is None:
        if value_tangent is not None or value_names:
            raise ValueError("value_tangent or value_names given without values")
        return None, None, ()
    if isinstance(values, Mapping):
        if value_names is not None:
            raise ValueError("value_names given with a mapping of values (the mapping names them)")
        value_names = tuple(values)
        tangents = value_tangent if value_tangent is not None else {}
        if not isinstance(tangents, Mapping):
            raise ValueError("value_tangent must be a mapping like values")
        unknown = sorted(set(tangents) - set(values))
        if unknown:
            raise ValueError(f"value_tangent for unknown value(s) {', '.join(unknown)}")
        cols = [np.asarray(values[k], dtype).reshape(-1) for k in value_names]
        bad = [k for k, c in zip(value_names, cols) if c.shape != (n,)]
        if bad:
            raise ValueError(f"value {bad[0]!r} has {np.size(values[bad[0]])} entries, expected one per node ({n}) (mismatched lengths)")
        values = np.stack(cols, axis=1) if cols else np.zeros((n, 0), dtype)
        value_tangent = np.stack([np.asarray(tangents.get(k, np.zeros(n)), dtype).reshape(-1) for k in value_names], axis=1) if cols else np.zeros((n, 0), dtype)
    values = np.asarray(values, dtype)
    value_tangent = np.zeros_like(values) if value_tangent is None else np.asarray(value_tangent, dtype)
    if values.ndim == 1 and value_names is not None and len(value_names) == 1:  # one scalar: (N,) is (N, 1)
        values, value_tangent = values[:, None], value_tangent.reshape(-1, 1)
    names = check_value_names(value_names or (), values.shape[1] if values.ndim == 2 else None)
    return values, value_tangent, names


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


def validate_arrays(position, radius, tangent, radius_tangent, segments, color=None, color_tangent=None, *, values=None, value_tangent=None, value_names=()) -> None:
    """Raise `ValueError` naming the first offending node or segment index (or value name)."""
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
    if values is not None:
        names = check_value_names(value_names)
        shapes["values"] = (np.asarray(values), (n, len(names)))
        shapes["value_tangent"] = (np.asarray(value_tangent), (n, len(names)))
    elif value_tangent is not None or value_names:
        raise ValueError("value_tangent or value_names given without values")
    for name, (a, shape) in shapes.items():
        if a.shape != shape:
            raise ValueError(f"{name} has shape {a.shape}, expected {shape} to match {n} nodes (mismatched lengths)")
    for name, a in [("position", position)] + [(k, v[0]) for k, v in shapes.items()]:
        bad = ~np.isfinite(a)
        if bad.any():
            i = _first_bad_row(bad)
            what = f"{name} {value_names[int(np.flatnonzero(bad[i])[0])]!r}" if name in ("values", "value_tangent") else name
            raise ValueError(f"{what} of node {i} is not finite (NaN or inf): {a[i]}")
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
        values=tubes.values,
        value_tangent=tubes.value_tangent,
        value_names=tubes.value_names,
    )
    return tubes


def concatenate(parts: Sequence[Tubes]) -> Tubes:
    """One `Tubes` from several (node indices offset, in order), every optional field kept:
    colour and values where all parts have them (the same value names), the first part's
    header. `ValueError` for an empty list or parts with different value names."""
    parts = list(parts)
    if not parts:
        raise ValueError("no tube sets to concatenate")
    names = parts[0].value_names
    for k, t in enumerate(parts):
        if t.value_names != names:
            raise ValueError(f"tube set {k} has values {list(t.value_names)}, the first has {list(names)}")
    offs = np.cumsum([0] + [t.num_nodes for t in parts[:-1]])
    cat = lambda name: None if any(getattr(t, name) is None for t in parts) else np.concatenate([np.asarray(getattr(t, name)) for t in parts])  # noqa: E731
    seg = np.concatenate([np.asarray(t.segments) + o for t, o in zip(parts, offs)])
    fields = {k: cat(k) for k in ("position", "radius", "tangent", "radius_tangent", "color", "color_tangent", "values", "value_tangent")}
    return Tubes.from_arrays(
        fields.pop("position"), fields.pop("radius"), fields.pop("tangent"), fields.pop("radius_tangent"), seg, fields.pop("color"), fields.pop("color_tangent"),
        value_names=names if fields["values"] is not None else None, header=parts[0].header, dtype=np.asarray(parts[0].position).dtype, **fields,
    )
