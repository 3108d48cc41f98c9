"""`cubic`: the exact cubic Hermite tube, without the quadratic split.

Works on whole segments given as cubic Bezier control points (4 per attribute,
`hermite_to_bezier`), through the same pipeline as every method (`tubejax._intersect`): h
is cubic and g of degree 6, so the derivative cascade for g runs deeper (g'''' in closed
form, then g''', g'', g', g: 3 + 4 + 5 + 6 = 18 searches), up to 4 intervals where g > 0,
and P1 of degree 10 (3 + 4 + ... + 10 = 52 searches) for the candidates of min f and max e.
This is the geometry the data describe; the split methods approximate it (see
`experiments/split_constant.py` for how far).
"""

from __future__ import annotations

import jax.numpy as jnp

from .._constants import ITERATIONS
from .._intersect import intersect as _intersect

#: Control points per attribute of one piece for this method (a whole cubic segment).
CONTROL_POINTS = 4


def hermite_to_bezier(n_i, t_i, n_j, t_j):
    """Cubic Bezier control points `(4, ...)` of the Hermite curve from n_i (tangent t_i) to
    n_j (tangent t_j) over t in [0, 1]: [n_i, n_i + t_i/3, n_j - t_j/3, n_j]."""
    return jnp.stack([n_i, n_i + t_i / 3.0, n_j - t_j / 3.0, n_j])


def intersect(origin, direction, control, control_radius, control_color=None, *, iterations=ITERATIONS, near=0.0):
    """Nearest hit beyond `near` of one ray with one cubic Bezier tube segment
    (`control (4,3)`, `control_radius (4,)`, optional `control_color (4,3)`); same outputs
    as `tubejax.intersect`, `t` the segment's own parameter."""
    if control.shape[-2] != CONTROL_POINTS:
        raise ValueError(f"the cubic method takes 4 control points per segment, got {control.shape[-2]}")
    return _intersect(origin, direction, control, control_radius, control_color, iterations=iterations, near=near)


def segment_pieces(tubes):
    """Whole segments of `tubes` as `SubSegments` with 4 Bezier control points each (half = 0)."""
    from .._split import SubSegments

    i, j = tubes.segments[:, 0], tubes.segments[:, 1]
    p = hermite_to_bezier(tubes.position[i], tubes.tangent[i], tubes.position[j], tubes.tangent[j]).swapaxes(0, 1)
    r = hermite_to_bezier(tubes.radius[i], tubes.radius_tangent[i], tubes.radius[j], tubes.radius_tangent[j]).swapaxes(0, 1)
    if tubes.color is None:
        col = jnp.ones_like(p)
    else:
        col = hermite_to_bezier(tubes.color[i], tubes.color_tangent[i], tubes.color[j], tubes.color_tangent[j]).swapaxes(0, 1)
    m = tubes.segments.shape[0]
    return SubSegments(control=p, control_radius=r, control_color=col, segment=jnp.arange(m, dtype=jnp.int32), half=jnp.zeros(m, jnp.int32))
