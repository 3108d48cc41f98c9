"""The error of a fitted tube against its input points, measured apart from the fitter.

Definitions (used by the fitter's acceptance test, the reports and the baselines alike):

- **distance** `d_k`: distance of input point `p_k` to the tube's centre curve,
  `min over all segments s and t in [0,1] of |p_k - C_s(t)|`. Measured by dense sampling
  (`samples` per segment, ends included) and a golden-section search in the two sample
  intervals beside the nearest sample (across a node where the sample is one; segments
  of a tube are taken in chain order). The value returned is the distance to an actual
  curve point, so it is never below the true distance (an upper bound, exact to the
  search's precision).
- **radius error** `e_k = |r_k - R_s(t)|` at that nearest curve point (the projected
  parameter).

A point is within tolerance `tau_k` when `d_k <= tau_k` and `e_k <= tau_k`. The kernel
works on segments (two Hermite ends each), so it serves chains with shared nodes and
baselines with per-segment tangents (B-splines) alike.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._split import hermite_eval

INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0


class Segments(eqx.Module):
    """Hermite segments of one tube, padded to `S`: position / tangent at both ends
    `(S, 2, 3)`, radius / radius tangent `(S, 2)`."""

    position: Float[Array, "S 2 3"]
    tangent: Float[Array, "S 2 3"]
    radius: Float[Array, "S 2"]
    radius_tangent: Float[Array, "S 2"]


def _curve(seg: Segments, s, t):
    return hermite_eval(seg.position[s, 0], seg.tangent[s, 0], seg.position[s, 1], seg.tangent[s, 1], t)


def _radius(seg: Segments, s, t):
    return hermite_eval(seg.radius[s, 0], seg.radius_tangent[s, 0], seg.radius[s, 1], seg.radius_tangent[s, 1], t)


def measure_tube(
    seg: Segments, n_seg: Int[Array, ""], points: Float[Array, "K 3"], radii: Float[Array, " K"], samples: int, golden_steps: int, chunk: int
) -> tuple[Float[Array, " K"], Float[Array, " K"], Int[Array, " K"], Float[Array, " K"]]:
    """Distance, radius error, segment and local parameter of the nearest curve point, per point."""
    n_pad = seg.position.shape[0]
    ts = jnp.linspace(0.0, 1.0, samples + 1, dtype=points.dtype)
    grid = jax.vmap(lambda s: jax.vmap(lambda t: _curve(seg, s, t))(ts))(jnp.arange(n_pad))  # (S, samples+1, 3)
    active = jnp.arange(n_pad) < n_seg
    h = 1.0 / samples

    def at(u):  # curve point at global parameter u in [0, n_seg] (segments in chain order)
        s = jnp.clip(jnp.floor(u), 0, n_seg - 1).astype(jnp.int32)
        return _curve(seg, s, u - s), s, u - s

    def nearest(p):
        d2 = jnp.sum((grid - p) ** 2, axis=-1)
        d2 = jnp.where(active[:, None], d2, jnp.inf)
        flat = jnp.argmin(d2)
        s0, j = flat // (samples + 1), flat % (samples + 1)
        u0 = s0 + ts[j]
        best = jnp.sqrt(d2[s0, j])
        # Golden section over the sample intervals on both sides, across a node if need be.
        lo, hi = jnp.maximum(u0 - h, 0.0), jnp.minimum(u0 + h, n_seg.astype(u0.dtype))
        f = lambda u: jnp.sum((at(u)[0] - p) ** 2)  # noqa: E731

        def golden(_, state):  # one new evaluation per step: the kept interior point is reused
            a, b, c, d, fc, fd = state
            left = fc < fd
            a, b = jnp.where(left, a, c), jnp.where(left, d, b)
            c_new, d_new = b - INV_PHI * (b - a), a + INV_PHI * (b - a)
            u_new = jnp.where(left, c_new, d_new)
            f_new = f(u_new)
            c, d = jnp.where(left, c_new, d), jnp.where(left, c, d_new)
            fc, fd = jnp.where(left, f_new, fd), jnp.where(left, fc, f_new)
            return a, b, c, d, fc, fd

        c0, d0 = hi - INV_PHI * (hi - lo), lo + INV_PHI * (hi - lo)
        a, b, *_ = jax.lax.fori_loop(0, golden_steps, golden, (lo, hi, c0, d0, f(c0), f(d0)))
        ug = 0.5 * (a + b)
        dg = jnp.sqrt(f(ug))
        _, sg, tg = at(ug)
        better = dg < best
        return jnp.where(better, dg, best), jnp.where(better, sg, s0), jnp.where(better, tg, ts[j])

    k = points.shape[0]
    pad = (-k) % chunk
    pts = jnp.concatenate([points, jnp.broadcast_to(points[-1:], (pad, 3))]).reshape(-1, chunk, 3)
    d, s, t = jax.lax.map(jax.vmap(nearest), pts)
    d, s, t = d.reshape(-1)[:k], s.reshape(-1)[:k], t.reshape(-1)[:k]
    rerr = jnp.abs(radii - jax.vmap(lambda s, t: _radius(seg, s, t))(s, t))
    return d, rerr, s.astype(jnp.int32), t


@eqx.filter_jit
def measure_tubes(seg: Segments, n_seg, points, radii, samples: int = 32, golden_steps: int = 30, chunk: int = 32):
    """`measure_tube` over a batch."""
    return jax.vmap(lambda a, b, c, d: measure_tube(a, b, c, d, samples, golden_steps, chunk))(seg, n_seg, points, radii)


def chain_segments(position, tangent, radius, radius_tangent) -> dict:
    """Numpy segment arrays of one chain (shared nodes) in the layout of `Segments`."""
    i = np.arange(len(position) - 1)
    pair = lambda a: np.stack([a[i], a[i + 1]], axis=1)  # noqa: E731
    return dict(position=pair(position), tangent=pair(tangent), radius=pair(radius), radius_tangent=pair(radius_tangent))
