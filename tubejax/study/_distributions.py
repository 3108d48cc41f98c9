"""Distributions of (ray, quadratic sub-segment) cases that look for trouble.

Each sampler is `sampler(key, n) -> Cases` (float64, jit-able, deterministic in `key`).
Besides a broad "uniform" one they concentrate on the configurations where root counts
are most likely to break: rays grazing the surface, rays through the end spheres, radius
close to the curvature radius, radius much larger than the segment (HotRoom-like),
strongly varying radius, almost straight segments, near-collinear control points, rays
running along the tube and ray origins inside it. Every case is finally moved by a random
similarity (rotation, translation, scale), which leaves the root counts unchanged but
exercises the kernel's ray-space normalisation as real data would.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._cases import Cases


def _unit(key, n):
    v = jax.random.normal(key, (n, 3))
    return v / jnp.linalg.norm(v, axis=-1, keepdims=True)


def _loguniform(key, n, lo, hi):
    return 10.0 ** jax.random.uniform(key, (n,), minval=lo, maxval=hi)


def _perp(d, v):
    """Component of v orthogonal to the unit vector d, normalised (d, v: (n,3))."""
    w = v - jnp.sum(v * d, axis=-1, keepdims=True) * d
    return w / jnp.maximum(jnp.linalg.norm(w, axis=-1, keepdims=True), 1e-300)


def _bezier(control, t):
    """Points (n,3) and first derivatives of quadratic Bezier curves at t (n,)."""
    b0, b1, b2 = control[:, 0], control[:, 1], control[:, 2]
    t = t[:, None]
    p = (1 - t) ** 2 * b0 + 2 * t * (1 - t) * b1 + t**2 * b2
    dp = 2 * (1 - t) * (b1 - b0) + 2 * t * (b2 - b1)
    return p, dp


def _radius_at(radius, t):
    return (1 - t) ** 2 * radius[:, 0] + 2 * t * (1 - t) * radius[:, 1] + t**2 * radius[:, 2]


def _segments(key, n, bend_lo=0.0, bend_hi=1.0, log_bend=False):
    """Control points: chord of length L in [0.2, 2], middle point bent by bend * L."""
    k = jax.random.split(key, 4)
    b0 = jax.random.uniform(k[0], (n, 3), minval=-1.0, maxval=1.0)
    length = jax.random.uniform(k[1], (n,), minval=0.2, maxval=2.0)
    b2 = b0 + length[:, None] * _unit(k[2], n)
    if log_bend:
        bend = _loguniform(k[3], n, bend_lo, bend_hi)
    else:
        bend = jax.random.uniform(k[3], (n,), minval=bend_lo, maxval=bend_hi)
    b1 = 0.5 * (b0 + b2) + (bend * length)[:, None] * _unit(jax.random.fold_in(k[3], 1), n)
    return jnp.stack([b0, b1, b2], axis=1), length


def _radii(key, n, scale, spread=0.3):
    """Three control radii around `scale` (n,), log-normally varied by `spread`."""
    return scale[:, None] * jnp.exp(spread * jax.random.normal(key, (n, 3)))


def _aimed_ray(key, control, radius, t_lo=-0.2, t_hi=1.2, rho_hi=1.5, dist=(2.0, 10.0)):
    """A ray from outside aimed at a point within rho * r(t*) of the curve point p(t*)."""
    n = control.shape[0]
    k = jax.random.split(key, 5)
    t = jax.random.uniform(k[0], (n,), minval=t_lo, maxval=t_hi)
    tc = jnp.clip(t, 0.0, 1.0)
    p, _ = _bezier(control, tc)
    r = jnp.abs(_radius_at(radius, tc))
    rho = jax.random.uniform(k[1], (n,), minval=0.0, maxval=rho_hi)
    aim = p + (rho * r)[:, None] * _unit(k[2], n)
    d = _unit(k[3], n)
    size = jnp.max(jnp.abs(control - control.mean(axis=1, keepdims=True)), axis=(1, 2)) + jnp.max(jnp.abs(radius), axis=1)
    back = jax.random.uniform(k[4], (n,), minval=dist[0], maxval=dist[1]) * size
    return aim - back[:, None] * d, d


def _similarity(key, cases: Cases) -> Cases:
    """Random rotation, translation in [-10, 10]^3 and scale in [0.1, 10] of whole cases."""
    n = cases.origin.shape[0]
    k = jax.random.split(key, 3)
    quat = jax.random.normal(k[0], (n, 4))
    w, x, y, z = (quat / jnp.linalg.norm(quat, axis=-1, keepdims=True)).T
    rot = jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            jnp.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            jnp.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )
    shift = jax.random.uniform(k[1], (n, 1, 3), minval=-10.0, maxval=10.0)
    scale = _loguniform(k[2], n, -1.0, 1.0)
    move = lambda p: scale[:, None, None] * jnp.einsum("nij,nkj->nki", rot, p) + shift  # noqa: E731
    return Cases(
        origin=move(cases.origin[:, None])[:, 0],
        direction=jnp.einsum("nij,nj->ni", rot, cases.direction),
        control=move(cases.control),
        control_radius=scale[:, None] * cases.control_radius,
    )


def _piece(key, n, splits, min_radius, max_radius, **radii):
    """`splits` keys and `n` random pieces: control points, chord length, and control radii
    drawn as a fraction in [min_radius, max_radius) of the chord (key 0: curve, key 1: radii)."""
    k = jax.random.split(key, splits)
    control, length = _segments(k[0], n)
    radius = _radii(k[1], n, length * jax.random.uniform(jax.random.fold_in(k[1], 1), (n,), minval=min_radius, maxval=max_radius), **radii)
    return k, control, length, radius


def _finish(key, control, radius, origin, direction) -> Cases:
    c = Cases(origin=origin, direction=direction, control=control, control_radius=radius)
    return _similarity(jax.random.fold_in(key, 99), c)


def uniform(key, n) -> Cases:
    """Broad: chord 0.2-2, bend up to the chord, radius 1-50 % of the chord, aimed rays."""
    k, control, length, radius = _piece(key, n, 3, 0.01, 0.5)
    o, d = _aimed_ray(k[2], control, radius)
    return _finish(key, control, radius, o, d)


def grazing(key, n) -> Cases:
    """Rays passing at (1 +- eps) r(t*) from p(t*), eps log-uniform in [1e-9, 1e-1]."""
    k, control, length, radius = _piece(key, n, 6, 0.02, 0.5)
    t = jax.random.uniform(k[2], (n,))
    p, _ = _bezier(control, t)
    r = _radius_at(radius, t)
    d = _unit(k[3], n)
    eps = _loguniform(k[4], n, -9.0, -1.0) * jnp.where(jax.random.bernoulli(k[5], 0.5, (n,)), 1.0, -1.0)
    side = _perp(d, _unit(jax.random.fold_in(k[5], 1), n))
    foot = p + ((1.0 + eps) * r)[:, None] * side
    origin = foot - (5.0 * (length + r))[:, None] * d
    return _finish(key, control, radius, origin, d)


def end_spheres(key, n) -> Cases:
    """Rays through the end spheres, mostly from beyond the end, roughly along the axis."""
    k, control, length, radius = _piece(key, n, 6, 0.05, 0.8, spread=0.6)
    end = jax.random.bernoulli(k[2], 0.5, (n,))
    t = jnp.where(end, 1.0, 0.0)
    p, dp = _bezier(control, t)
    axis = dp / jnp.linalg.norm(dp, axis=-1, keepdims=True) * jnp.where(end, 1.0, -1.0)[:, None]  # outward
    r = jnp.abs(_radius_at(radius, t))
    aim = p + (r * jax.random.uniform(k[3], (n,), maxval=1.2))[:, None] * _unit(k[4], n)
    spread = jax.random.uniform(k[5], (n,), maxval=1.5)[:, None]
    d = -axis + spread * _unit(jax.random.fold_in(k[5], 1), n)
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    origin = aim - (4.0 * (length + r))[:, None] * d
    return _finish(key, control, radius, origin, d)


def curvature(key, n) -> Cases:
    """Symmetric bend with curvature radius 1/H at the vertex; radius (1 + delta)/H."""
    k = jax.random.split(key, 5)
    height = _loguniform(k[0], n, -1.0, 0.7)
    zero = jnp.zeros(n)
    control = jnp.stack(
        [jnp.stack([-jnp.ones(n), zero, zero], -1), jnp.stack([zero, height, zero], -1), jnp.stack([jnp.ones(n), zero, zero], -1)],
        axis=1,
    )
    delta = jax.random.uniform(k[1], (n,), minval=-0.5, maxval=0.5)
    base = (1.0 + delta) / height
    radius = base[:, None] * jnp.exp(0.05 * jax.random.normal(k[2], (n, 3)))
    o, d = _aimed_ray(k[3], control, radius, t_lo=0.0, t_hi=1.0, rho_hi=1.2)
    return _finish(key, control, radius, o, d)


def hotroom(key, n) -> Cases:
    """Radius 1-20 times the chord length (short segments of thick tubes)."""
    k = jax.random.split(key, 3)
    control, length = _segments(k[0], n)
    radius = _radii(k[1], n, length * _loguniform(jax.random.fold_in(k[1], 1), n, 0.0, 1.3), spread=0.2)
    o, d = _aimed_ray(k[2], control, radius, rho_hi=1.1)
    return _finish(key, control, radius, o, d)


def varying_radius(key, n) -> Cases:
    """Control radii log-uniform over three decades each; 10 % with a negative middle radius."""
    k = jax.random.split(key, 4)
    control, length = _segments(k[0], n)
    radius = length[:, None] * 10.0 ** jax.random.uniform(k[1], (n, 3), minval=-3.0, maxval=0.0)
    flip = jax.random.bernoulli(k[2], 0.1, (n,))
    radius = radius.at[:, 1].multiply(jnp.where(flip, -1.0, 1.0))
    o, d = _aimed_ray(k[3], control, radius, rho_hi=1.2)
    return _finish(key, control, radius, o, d)


def straight(key, n) -> Cases:
    """Almost straight: middle point off the chord by 1e-8 to 1e-2 of the chord."""
    k = jax.random.split(key, 3)
    control, length = _segments(k[0], n, -8.0, -2.0, log_bend=True)
    radius = _radii(k[1], n, length * jax.random.uniform(jax.random.fold_in(k[1], 1), (n,), minval=0.01, maxval=0.5))
    o, d = _aimed_ray(k[2], control, radius)
    return _finish(key, control, radius, o, d)


def collinear(key, n) -> Cases:
    """Control points on a line, middle one anywhere (also beyond the ends: the curve folds back)."""
    k = jax.random.split(key, 5)
    b0 = jax.random.uniform(k[0], (n, 3), minval=-1.0, maxval=1.0)
    length = jax.random.uniform(k[1], (n,), minval=0.2, maxval=2.0)
    u = _unit(k[2], n)
    lam = jax.random.uniform(k[3], (n,), minval=-1.0, maxval=2.0)
    noise = (_loguniform(k[4], n, -8.0, -2.0) * length)[:, None] * _unit(jax.random.fold_in(k[4], 1), n)
    control = jnp.stack([b0, b0 + (lam * length)[:, None] * u + noise, b0 + length[:, None] * u], axis=1)
    radius = _radii(jax.random.fold_in(key, 7), n, length * jax.random.uniform(jax.random.fold_in(key, 8), (n,), minval=0.01, maxval=0.5))
    o, d = _aimed_ray(jax.random.fold_in(key, 9), control, radius)
    return _finish(key, control, radius, o, d)


def axial(key, n) -> Cases:
    """Rays running along the chord, offset within the radius, tilted by up to 0.3 rad."""
    k = jax.random.split(key, 6)
    control, length = _segments(k[0], n, 0.0, 0.6)
    radius = _radii(k[1], n, length * jax.random.uniform(jax.random.fold_in(k[1], 1), (n,), minval=0.05, maxval=0.6), spread=0.5)
    chord = control[:, 2] - control[:, 0]
    u = chord / jnp.linalg.norm(chord, axis=-1, keepdims=True)
    tilt = jax.random.uniform(k[2], (n,), maxval=0.3)[:, None] * _unit(k[3], n)
    d = u + tilt
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    r = jnp.abs(radius).max(axis=1)
    start = control[:, 0] - jax.random.uniform(k[4], (n,), minval=0.0, maxval=2.0)[:, None] * chord
    offset = (r * jax.random.uniform(k[5], (n,), maxval=1.2))[:, None] * _perp(d, _unit(jax.random.fold_in(k[5], 1), n))
    origin = start + offset
    return _finish(key, control, radius, origin, d)


def inside(key, n) -> Cases:
    """Ray origins inside the tube (the kernel then takes the exit point), random directions."""
    k, control, length, radius = _piece(key, n, 5, 0.05, 0.6)
    t = jax.random.uniform(k[2], (n,))
    p, _ = _bezier(control, t)
    r = jnp.abs(_radius_at(radius, t))
    origin = p + (r * jax.random.uniform(k[3], (n,), maxval=0.95))[:, None] * _unit(k[4], n)
    d = _unit(jax.random.fold_in(k[4], 1), n)
    return _finish(key, control, radius, origin, d)


#: Name -> sampler. "uniform" first; the others look for trouble.
DISTRIBUTIONS = {
    "uniform": uniform,
    "grazing": grazing,
    "end_spheres": end_spheres,
    "curvature": curvature,
    "hotroom": hotroom,
    "varying_radius": varying_radius,
    "straight": straight,
    "collinear": collinear,
    "axial": axial,
    "inside": inside,
}


def sample(name: str, key, n: int) -> Cases:
    """`n` cases of the named distribution (see `DISTRIBUTIONS`)."""
    if name not in DISTRIBUTIONS:
        raise ValueError(f"unknown distribution {name!r}; known: {', '.join(DISTRIBUTIONS)}")
    if n < 1:
        raise ValueError(f"number of cases must be positive, got {n}")
    return DISTRIBUTIONS[name](key, n)
