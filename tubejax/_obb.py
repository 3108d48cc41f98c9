"""Oriented bounding boxes of quadratic tube sub-segments (paper Sect. 3.2, Fig. 2)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._constants import OBB_DEGENERATE, OBB_LENGTH_FLOOR
from ._frame import ray_frame
from ._poly import bezier_to_monomial, poly_derivative, poly_eval
from ._roots import quadratic_roots


class OBB(eqx.Module):
    """Box `{R^T u : lower <= u <= upper}`: rows of `axes` are the box's x, y, z directions."""

    axes: Float[Array, "... 3 3"]
    lower: Float[Array, "... 3"]
    upper: Float[Array, "... 3"]

    @property
    def matrix(self) -> Float[Array, "... 4 4"]:
        """The paper's M: maps the unit cube [0, 1]^3 (homogeneous) onto the box."""
        ext = self.upper - self.lower
        lin = jnp.swapaxes(self.axes, -1, -2) * ext[..., None, :]
        trans = jnp.einsum("...ji,...j->...i", self.axes, self.lower)
        top = jnp.concatenate([lin, trans[..., :, None]], axis=-1)
        bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], top.dtype), top.shape[:-2] + (1, 4))
        return jnp.concatenate([top, bottom], axis=-2)

    def contains(self, points: Float[Array, "... 3"], tol=0.0):
        """Whether world `points` lie inside the box (broadcast over leading axes)."""
        u = jnp.einsum("...ij,...j->...i", self.axes, points)
        return jnp.all((u >= self.lower - tol) & (u <= self.upper + tol), axis=-1)


def _unit_or(v, fallback):
    n = jnp.linalg.norm(v)
    return jnp.where(n > 0, v / jnp.where(n > 0, n, 1.0), fallback)


def obb_axes(control: Float[Array, "K 3"], control_radius: Float[Array, "K"]) -> Float[Array, "3 3"]:
    """Box frame: x along the chord, y the start tangent made orthogonal to x, z = x cross y.

    Any Bezier degree (K = 3 or 4 control points): the chord is last - first control point,
    the start tangent the direction of control[1] - control[0].

    Degenerate cases: a chord shorter than OBB_DEGENERATE (relative to the segment's size)
    uses the start tangent b1 - b0 as x; if that is short too, the world axes. A tangent
    collinear with x takes any unit vector orthogonal to x.
    """
    dtype = control.dtype
    b0, b1, b2 = control[0], control[1], control[-1]
    size = jnp.maximum(jnp.max(jnp.abs(control - b0)), jnp.max(jnp.abs(control_radius)))
    eps = OBB_DEGENERATE * jnp.maximum(size, OBB_LENGTH_FLOOR)
    chord, tan = b2 - b0, b1 - b0
    ex = jnp.array([1.0, 0.0, 0.0], dtype)
    x = jnp.where(
        jnp.linalg.norm(chord) > eps,
        chord / jnp.maximum(jnp.linalg.norm(chord), OBB_LENGTH_FLOOR),
        jnp.where(jnp.linalg.norm(tan) > eps, tan / jnp.maximum(jnp.linalg.norm(tan), OBB_LENGTH_FLOOR), ex),
    )
    v = tan - x * jnp.dot(tan, x)
    any_orth = ray_frame(x)[1]
    y = jnp.where(jnp.linalg.norm(v) > eps, _unit_or(v, any_orth), any_orth)
    z = jnp.cross(x, y)
    return jnp.stack([x, y, z])


def obb(control: Float[Array, "K 3"], control_radius: Float[Array, "K"]) -> OBB:
    """Tight oriented box of one tube piece (K = 3: a quadratic sub-segment, K = 4: a cubic
    Bezier segment, the `cubic` method's piece); vmappable.

    Axes as `obb_axes` (chord, start tangent). Extents are the exact extrema of
    q_axis(t) -/+ r(t) over t in [0, 1], from t = 0, 1 and the roots of the derivative (linear
    or quadratic, `quadratic_roots`). Both signs bound each side so that a radius curve
    dipping below zero (|r| is the tube) stays covered.
    """
    axes = obb_axes(control, control_radius)
    q = control @ axes.T  # (K points, 3 axes)
    lows, highs = [], []
    for s in (-1.0, 1.0):
        u = bezier_to_monomial(q + s * control_radius[:, None])  # (K coeffs, 3 axes)
        du = poly_derivative(u)
        du = jnp.concatenate([du, jnp.zeros((3 - du.shape[0], 3), du.dtype)]) if du.shape[0] < 3 else du
        t1, t2 = quadratic_roots(du[2], du[1], du[0])  # a missing root is 1.0
        vals = poly_eval(u, jnp.stack([jnp.zeros_like(t1), jnp.ones_like(t1), t1, t2]))
        lows.append(vals.min(axis=0))
        highs.append(vals.max(axis=0))
    return OBB(axes=axes, lower=jnp.minimum(*lows), upper=jnp.maximum(*highs))


def obb_cubic(control: Float[Array, "4 3"], control_radius: Float[Array, "4"]) -> OBB:
    """`obb` of one cubic Bezier tube segment (the `cubic` method's piece)."""
    if control.shape[0] != 4:
        raise ValueError(f"obb_cubic takes 4 control points, got {control.shape[0]}")
    return obb(control, control_radius)
