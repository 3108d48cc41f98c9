"""Closed-form surfaces where every split constant gives the same tube (float32, 1e-5 rel)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tubejax import Tubes, split, trace

RTOL = 1e-5


def straight(p0, p1, r0, r1):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    return Tubes.from_arrays([p0, p1], [r0, r1], [p1 - p0, p1 - p0], [r1 - r0, r1 - r0], [[0, 1]], dtype=np.float32)


def capsule_entry(o, d, a, b, r):
    """Ray / capsule (cylinder + hemispherical caps) entry, Inigo Quilez's closed form."""
    ba, oa = b - a, o - a
    baba, bard, baoa = ba @ ba, ba @ d, ba @ oa
    rdoa, oaoa = d @ oa, oa @ oa
    A = baba - bard * bard
    B = baba * rdoa - baoa * bard
    C = baba * oaoa - baoa * baoa - r * r * baba
    h = B * B - A * C
    if h >= 0:
        t = (-B - np.sqrt(h)) / A
        y = baoa + t * bard
        if 0 < y < baba:
            return t
        oc = oa if y <= 0 else o - b
        B2, C2 = d @ oc, oc @ oc - r * r
        h2 = B2 * B2 - C2
        if h2 > 0:
            return -B2 - np.sqrt(h2)
    return np.inf


def round_cone_entry(o, d, a, b, ra, rb):
    """Entry into the union of spheres along [a, b] with linear radius, in closed form.

    f(t) = h(t) - sqrt(g(t)) with h linear and g quadratic: f' = 0 iff 4 h'^2 g = g'^2 (with
    h' g' >= 0), a quadratic equation; candidates are its roots and the two ends.
    """
    ax = np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.5 else [0, 1.0, 0])
    ax /= np.linalg.norm(ax)
    bx = np.cross(d, ax)
    R = np.stack([d, ax, bx])
    pa, pb = R @ (a - o), R @ (b - o)
    h0, h1 = pa[0], pb[0] - pa[0]
    # g(t) = (ra + t dr)^2 - |q0 + t dq|^2 over y, z.
    dr = rb - ra
    q0, dq = pa[1:], pb[1:] - pa[1:]
    g2, g1, g0 = dr * dr - dq @ dq, 2 * (ra * dr - q0 @ dq), ra * ra - q0 @ q0
    g = lambda t: g0 + g1 * t + g2 * t * t  # noqa: E731
    f = lambda t: h0 + h1 * t - np.sqrt(g(t)) if g(t) >= 0 else np.inf  # noqa: E731
    # 4 h1^2 (g0 + g1 t + g2 t^2) - (g1 + 2 g2 t)^2 = 0
    A = 4 * h1 * h1 * g2 - 4 * g2 * g2
    B = 4 * h1 * h1 * g1 - 4 * g1 * g2
    C = 4 * h1 * h1 * g0 - g1 * g1
    cands = [0.0, 1.0]
    if abs(A) > 1e-14:
        disc = B * B - 4 * A * C
        if disc >= 0:
            cands += [(-B + s * np.sqrt(disc)) / (2 * A) for s in (1, -1)]
    elif abs(B) > 1e-14:
        cands.append(-C / B)
    return min(f(t) for t in cands if 0 <= t <= 1)


def make_rays(rng, n, centre, spread, dist=8.0):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    target = centre + rng.uniform(-spread, spread, (n, 3))
    return target - dist * d, d


@pytest.mark.parametrize("c", [0.25, 1 / 3, 0.2667])
def test_capsule(c):
    rng = np.random.default_rng(1)
    a, b, r = np.array([-1.0, 0.2, 0.1]), np.array([1.2, -0.3, 0.4]), 0.35
    o, d = make_rays(rng, 400, 0.5 * (a + b), 1.0)
    res = trace(o.astype(np.float32), d.astype(np.float32), straight(a, b, r, r), split_constant=c)
    ref = np.array([capsule_entry(o[i], d[i], a, b, r) for i in range(len(o))])
    hit = np.isfinite(ref)
    assert hit.sum() > 100 and (~hit).sum() > 50
    # Away from the silhouette (grazing within 1e-4 r), hit/miss agree exactly.
    graze = np.array([abs(_line_clearance(o[i], d[i], a, b, r, r)) < 1e-4 * r for i in range(len(o))])
    assert np.array_equal(res.hit[~graze], hit[~graze])
    both = res.hit & hit
    np.testing.assert_allclose(res.distance[both], ref[both], rtol=RTOL)


def _line_clearance(o, d, a, b, ra, rb, n=20001):
    t = np.linspace(0, 1, n)[:, None]
    p = a + t * (b - a)
    w = p - o
    perp = w - (w @ d)[:, None] * d
    return np.min(np.linalg.norm(perp, axis=1) - (ra + t[:, 0] * (rb - ra)))


@pytest.mark.parametrize("c", [0.25, 1 / 3])
def test_sphere_zero_length_segment(c):
    rng = np.random.default_rng(2)
    p, r = np.array([0.3, -0.2, 0.5]), 0.8
    tubes = Tubes.from_arrays([p, p], [r, r], np.zeros((2, 3)), dtype=np.float32)
    o, d = make_rays(rng, 300, p, 0.9)
    res = trace(o.astype(np.float32), d.astype(np.float32), tubes, split_constant=c)
    w = p - o
    proj = np.sum(w * d, 1)
    disc = r * r - (np.sum(w * w, 1) - proj**2)
    hit = disc > 1e-4 * r * r
    ref = proj - np.sqrt(np.maximum(disc, 0))
    assert np.array_equal(res.hit[np.abs(disc) > 1e-4], hit[np.abs(disc) > 1e-4])
    np.testing.assert_allclose(res.distance[hit], ref[hit], rtol=RTOL)
    # Normals of a sphere point from the centre to the hit point.
    pts = o[hit] + res.distance[hit, None] * d[hit]
    np.testing.assert_allclose(res.normal[hit], (pts - p) / r, atol=2e-4)


@pytest.mark.parametrize("c", [0.25, 1 / 3])
def test_round_cone(c):
    rng = np.random.default_rng(3)
    a, b, ra, rb = np.array([0.0, 0, 0]), np.array([2.0, 0.5, -0.3]), 0.2, 0.6
    o, d = make_rays(rng, 400, 0.5 * (a + b), 1.0)
    res = trace(o.astype(np.float32), d.astype(np.float32), straight(a, b, ra, rb), split_constant=c)
    ref = np.array([round_cone_entry(o[i], d[i], a, b, ra, rb) for i in range(len(o))])
    hit = np.isfinite(ref)
    graze = np.array([abs(_line_clearance(o[i], d[i], a, b, ra, rb)) < 1e-4 for i in range(len(o))])
    assert hit.sum() > 100
    assert np.array_equal(res.hit[~graze], hit[~graze])
    both = res.hit & hit
    np.testing.assert_allclose(res.distance[both], ref[both], rtol=RTOL)


def test_origin_inside_exits_and_behind_is_ignored():
    a, b, r = np.array([-2.0, 0, 0]), np.array([2.0, 0, 0]), 0.5
    tubes = straight(a, b, r, r)
    # Inside the capsule, looking sideways: exit at the wall, outward normal.
    res = trace(np.array([[0.3, 0.1, 0.0]], np.float32), np.array([[0, 0, 1.0]], np.float32), tubes)
    assert res.hit[0]
    np.testing.assert_allclose(res.distance[0], np.sqrt(r * r - 0.01), rtol=RTOL)
    np.testing.assert_allclose(res.normal[0], [0, 0.2, np.sqrt(1 - 0.04)], atol=1e-3)
    # Tube wholly behind the ray: no hit.
    res = trace(np.array([[0.0, 0, 3.0]], np.float32), np.array([[0, 0, 1.0]], np.float32), tubes)
    assert not res.hit[0]
    # `near` beyond the entry: the exit is reported (a near plane cutting the tube).
    res = trace(np.array([[0.0, 0, -3.0]], np.float32), np.array([[0, 0, 1.0]], np.float32), tubes, near=3.0)
    np.testing.assert_allclose(res.distance[0], 3.5, rtol=RTOL)


def test_float32_and_float64_dtypes_preserved():
    tubes = straight([0, 0, 0], [1, 0, 0], 0.2, 0.2)
    sub = split(tubes)
    from tubejax import intersect

    for dt in (jnp.float32, jnp.float64):
        h = jax.jit(intersect)(jnp.array([0.5, 0, -2], dt), jnp.array([0, 0, 1.0], dt), sub.control[0].astype(dt), sub.control_radius[0].astype(dt))
        assert h.distance.dtype == dt and h.normal.dtype == dt
        np.testing.assert_allclose(float(h.distance), 1.8, rtol=1e-6)
