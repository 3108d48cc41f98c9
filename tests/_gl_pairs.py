"""Random (ray, sub-segment) pairs for the GLSL-vs-JAX tests, and an independent float64
measure of how close each ray comes to grazing the tube (its signed clearance)."""

from __future__ import annotations

import numpy as np

#: Ray origins lie this far from the aimed point: well outside every sub-segment (controls
#: ~ N(0, 0.6)), so a ray and its line meet the same surface.
DISTANCE = 8.0


def bezier(ctrl, t):
    """Quadratic Bezier `(P, 3[, k])` controls at `t (P, T)` -> `(P, T[, k])` (float64)."""
    s = 1 - t
    w = np.stack([s * s, 2 * s * t, t * t], axis=-1)  # (P, T, 3)
    return np.einsum("ptk,pk...->pt...", w, ctrl)


def random_pairs(n, rng):
    """Rays from DISTANCE aimed near curved sub-segments (about half hit), as tubejax.bench."""
    ctrl = rng.normal(0, 0.6, (n, 3, 3))
    rad = rng.uniform(0.05, 0.3, (n, 3))
    t = rng.uniform(0, 1, (n, 1))
    target = bezier(ctrl, t)[:, 0] + rng.normal(0, 0.2, (n, 3))
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return target - DISTANCE * d, d, ctrl, rad


def grazing_pairs(n, rng):
    """Rays tangent to the sphere at a random curve point, offset from it by +-r 10^U(-7,-1)
    along the sphere normal: most graze the tube, some pass just inside or outside."""
    ctrl = rng.normal(0, 0.6, (n, 3, 3))
    rad = rng.uniform(0.05, 0.3, (n, 3))
    t = rng.uniform(0, 1, (n, 1))
    p = bezier(ctrl, t)[:, 0]
    r = bezier(rad[..., None], t)[:, 0, 0]
    tan = 2 * ((1 - t) * (ctrl[:, 1] - ctrl[:, 0]) + t * (ctrl[:, 2] - ctrl[:, 1]))
    tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-12)
    nrm = rng.normal(0, 1, (n, 3))
    nrm -= tan * np.sum(nrm * tan, 1, keepdims=True)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    d = rng.normal(0, 1, (n, 3))
    d -= nrm * np.sum(d * nrm, 1, keepdims=True)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    off = np.abs(r) * 10 ** rng.uniform(-7, -1, n) * rng.choice([-1.0, 1.0], n)
    q = p + (np.abs(r) + off)[:, None] * nrm
    return q - DISTANCE * d, d, ctrl, rad


def _poly_g(o, d, ctrl, rad):
    """Ascending coefficients `(P, 5)` of g(t) = r(t)^2 - dist(c(t), ray line)^2 (float64)."""
    m = np.stack([ctrl[:, 0] - o, 2 * (ctrl[:, 1] - ctrl[:, 0]), ctrl[:, 0] - 2 * ctrl[:, 1] + ctrl[:, 2]], 1)
    m = m - np.einsum("pkj,pj->pk", m, d)[..., None] * d[:, None]  # components across the ray
    rm = np.stack([rad[:, 0], 2 * (rad[:, 1] - rad[:, 0]), rad[:, 0] - 2 * rad[:, 1] + rad[:, 2]], 1)

    def mul(a, b):
        return np.stack(
            [a[:, 0] * b[:, 0], a[:, 0] * b[:, 1] + a[:, 1] * b[:, 0], a[:, 0] * b[:, 2] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 0], a[:, 1] * b[:, 2] + a[:, 2] * b[:, 1], a[:, 2] * b[:, 2]],
            1,
        )

    return mul(rm, rm) - sum(mul(m[..., j], m[..., j]) for j in range(3))


def critical_points(g):
    """`(P, 5)` parameters: t = 0, 1 and the real roots of g' clipped to [0, 1] (else 0)."""
    dg = g[:, 1:] * np.arange(1, 5)
    lead = np.where(np.abs(dg[:, 3]) > 1e-300, dg[:, 3], 1e-300)
    comp = np.zeros((len(g), 3, 3))
    comp[:, 1, 0] = comp[:, 2, 1] = 1.0
    comp[:, :, 2] = -dg[:, :3] / lead[:, None]
    roots = np.linalg.eigvals(comp)
    real = np.where(np.abs(roots.imag) < 1e-9, np.clip(roots.real, 0, 1), 0.0)
    return np.concatenate([np.zeros((len(g), 1)), np.ones((len(g), 1)), real], 1)


def tangency(o, d, ctrl, rad):
    """Exact (float64) hit flag and how close the ray comes to touching the tube surface.

    g(t) = r(t)^2 - dist(c(t), ray line)^2 is a quartic; the line meets the tube iff max g > 0
    on [0, 1]. The line touches the tube surface (or an end sphere) where a critical value
    of g (at t = 0, 1 or a root of g') is 0, so the closeness is the smallest |r(t) -
    dist(c(t), line)| over those t (world units; origins lie well outside the tube, where the
    ray and its line meet the same surface). Returns `(hit, closeness)`.
    """
    g = _poly_g(o, d, ctrl, rad)
    t = critical_points(g)
    vals = sum(g[:, k : k + 1] * t**k for k in range(5))
    s = 1 - t
    r = np.abs(s * s * rad[:, :1] + 2 * s * t * rad[:, 1:2] + t * t * rad[:, 2:])
    rho = np.sqrt(np.maximum(r * r - vals, 0.0))
    close = np.min(np.abs(vals) / (r + rho + 1e-300), axis=1)
    return vals.max(1) > 0, close


def sphere_speed(ctrl, rad):
    """max |c'(t)| + max |r'(t)| over [0, 1]: how far the sphere moves per unit of t (both
    derivatives are linear in t, so the maxima are at the ends)."""
    dc = 2 * np.stack([ctrl[:, 1] - ctrl[:, 0], ctrl[:, 2] - ctrl[:, 1]], 1)
    dr = 2 * np.stack([rad[:, 1] - rad[:, 0], rad[:, 2] - rad[:, 1]], 1)
    return np.linalg.norm(dc, axis=2).max(1) + np.abs(dr).max(1)


def ray_scale(o, d, ctrl, rad):
    """The kernel's normalising length: max |ray-space coordinate| of the controls, or |radius|."""
    centre = ctrl.mean(1)
    foot = o + np.sum((centre - o) * d, 1, keepdims=True) * d
    return np.maximum(np.abs(ctrl - foot[:, None]).max((1, 2)), np.abs(rad).max(1))
