"""Re-centring a scene on the host in float64, so the float32 work sees small coordinates.

A float32 coordinate near 1e7 has a spacing of 1: a tube of radius 0.1 there, and the rays
aimed at it, lose everything in the kernel's float32 arithmetic (blank images, hits at the
wrong segment). The entry points (`trace`, `render_trace`, `render_raster`,
`tubejax.gl.TubeRenderer` / `render_gl`, `tubejax.gl.trace_gl`) therefore subtract one
offset from the node positions and from the ray origins or the camera, in float64, before
anything is cast to float32. What they return (distances along the ray, t, segment ids,
normals, colours) does not change under a translation, so nothing is shifted back.

The offset is the centre of the nodes' bounding box rounded to a multiple of q, the power
of two >= 8 times the box's size: it is 0 for every scene within a few times its size of
the origin (those are left exactly as they are; they lose at most 3 bits to the distance
from the origin), and for float32 input the subtraction is exact in float64, so the scene
far away becomes the same scene near the origin (up to a shift by a multiple of q).

Where the data itself is beyond float32 (a radius below the float32 spacing at its node's
position even after re-centring, i.e. an extent / radius ratio beyond 2^23), `scene_offset`
warns, naming the node.
"""

from __future__ import annotations

import dataclasses
import warnings

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from ._model import Tubes


def scene_offset(tubes: Tubes) -> Float[np.ndarray, "3"]:
    """The float64 offset that re-centres `tubes` (zeros for a scene near the origin); warns
    where a float32 set has a radius float32 cannot resolve at its position."""
    p = np.asarray(tubes.position, np.float64)
    r = np.asarray(tubes.radius, np.float64)
    if p.ndim != 2 or p.shape[1:] != (3,) or not (len(p) and np.isfinite(p).all() and np.isfinite(r).all()):
        return np.zeros(3)  # nothing to re-centre; validation names what is wrong
    lo, hi = p.min(0), p.max(0)
    size = max(float(np.max(hi - lo)), float(r.max()), np.finfo(np.float64).tiny)
    q = 2.0 ** (np.ceil(np.log2(size)) + 3)
    offset = np.round(0.5 * (lo + hi) / q) * q
    if np.dtype(tubes.position.dtype) == np.float32:
        spacing = np.spacing(np.abs(p - offset).max(1).astype(np.float32)).astype(np.float64)
        thin = (r > 0) & (r < spacing)
        if thin.any():
            i = int(np.flatnonzero(thin)[0])
            warnings.warn(
                f"radius of node {i} ({r[i]:.3g}) is below the float32 spacing ({spacing[i]:.3g}) at its position, even after re-centring "
                f"({int(thin.sum())} such node(s)): float32 cannot resolve the tube there; use float64 tubes or scale the scene",
                stacklevel=3,
            )
    return offset


def shift_tubes(tubes: Tubes, offset) -> Tubes:
    """`tubes` with `offset` subtracted from the positions (in float64, cast back)."""
    if not np.any(offset):
        return tubes
    p = (np.asarray(tubes.position, np.float64) - offset).astype(tubes.position.dtype)
    return eqx.tree_at(lambda t: t.position, tubes, jnp.asarray(p))


def shift_points(points, offset):
    """`points (R,3)` with `offset` subtracted, in float64 (unchanged when it is zero)."""
    p = np.asarray(points, np.float64)
    if not np.any(offset) or p.ndim != 2 or p.shape[1] != 3:
        return points  # nothing to do, or a shape error that `check_rays` reports
    return p - offset


def shift_camera(camera, offset):
    """`camera` with its eye and target moved by -`offset` (float64)."""
    if not np.any(offset):
        return camera
    move = lambda v: tuple(float(x) for x in np.asarray(v, np.float64) - offset)  # noqa: E731
    return dataclasses.replace(camera, eye=move(camera.eye), target=move(camera.target))
