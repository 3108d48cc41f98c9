"""The intersection on the study's case files, where the paper's root-count claims fail.

Every case of `tests/data/root_claims_kernel_miss.npz` and `root_claims_counterexamples.npz`
has an interval closed at both ends (g > 0 on all of [0, 1]) on which claim (a) or (c) is
false; `root_claims_g_near_double_root.npz` is the near-double root of g that the float64
floor fixes. The reference is `tubejax.reference` (plain-numpy float64 brute force over the
balls of the tube, with golden-section refinement; no code shared with the kernels), fed the
quadratic sub-segment as the cubic Hermite curve it is (tangents 2 (b1 - b0), 2 (b2 - b1)).
Errors are relative to the piece's size (chord + largest radius).

Tolerances: float64 with 40 halvings 1e-6 (bisection to 2^-40 of [0, 1]; the paper's
scheme alone is off by 4e-4 and 1.5e-2 on the kernel-miss cases); float32 with the
renderer's 10 halvings 5e-5: the hit is a minimum of f, so a parameter error dt moves it by
~ f'' dt^2 / 2 (dt ~ 2^-11), plus float32 rounding of g (~1e-6 of the size here).
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tubejax import reference
from tubejax.methods import get_method
from tubejax.methods.cubic import hermite_to_bezier
from tubejax.study import load_cases
from test_study_kernel import near_double_root

DATA = Path(__file__).resolve().parent / "data"
CLAIM_FILES = ("root_claims_kernel_miss.npz", "root_claims_counterexamples.npz")
NEAR_DOUBLE = "root_claims_g_near_double_root.npz"
TOL64, TOL32 = 1e-6, 5e-5


def cases(*names):
    """Concatenated case arrays (origin, direction, control, control_radius) of the files."""
    # The near-double-root case has an end radius < 0 (f sees only r^2), which load_cases refuses.
    parts = [near_double_root() if n == NEAR_DOUBLE else load_cases(DATA / n) for n in names]
    return [np.concatenate([np.asarray(getattr(p, f), np.float64) for p in parts]) for f in ("origin", "direction", "control", "control_radius")]


def hermite(control, radius):
    """Quadratic Bezier pieces as cubic Hermite `reference.Segments` (the same curve)."""
    c, r = control, radius
    return reference.Segments(c[:, 0], 2 * (c[:, 1] - c[:, 0]), c[:, 2], 2 * (c[:, 2] - c[:, 1]), r[:, 0], 2 * (r[:, 1] - r[:, 0]), r[:, 2], 2 * (r[:, 2] - r[:, 1]))


def size(control, radius):
    return np.linalg.norm(control[:, -1] - control[:, 0], axis=1) + np.abs(radius).max(1)


_REF = {}


def truth(names):
    """Reference hits of the files' cases (cached)."""
    if names not in _REF:
        o, d, c, r = cases(*names)
        _REF[names] = reference.intersect_pairs(o, d, hermite(c, r), samples=4097)
    return _REF[names]


def errors(hit, dist, ref, scale):
    """|distance error| / scale; inf where hit and miss disagree."""
    hit, dist = np.asarray(hit), np.asarray(dist, np.float64)
    return np.where(hit & ref["hit"], np.abs(dist - ref["distance"]) / scale, np.where(hit == ref["hit"], 0.0, np.inf))


def run(method, dtype, iterations, o, d, c, r):
    m = get_method(method)
    f = jax.jit(jax.vmap(lambda *a: m.intersect(*a, iterations=iterations)))
    return f(*(jnp.asarray(x, dtype) for x in (o, d, c, r)))


def elevate(b):
    """Quadratic Bezier controls `(P, 3, ...)` -> the same curve as a cubic `(P, 4, ...)`."""
    return np.stack([b[:, 0], (b[:, 0] + 2 * b[:, 1]) / 3, (2 * b[:, 1] + b[:, 2]) / 3, b[:, 2]], 1)


def test_reference_sees_the_closed_closed_intervals():
    """The cases are what the files say: every ray hits, and g > 0 at both ends of the piece
    (the balls at t = 0 and t = 1 both meet the ray's line): an interval closed at both ends."""
    o, d, c, r = cases(*CLAIM_FILES)
    assert truth(CLAIM_FILES)["hit"].all()
    for t in (0, 2):
        rel = c[:, t] - o
        across = rel - np.sum(rel * d, 1, keepdims=True) * d / np.sum(d * d, 1, keepdims=True)
        assert np.all(np.linalg.norm(across, axis=1) < np.abs(r[:, t]))


@pytest.mark.parametrize("dtype, iterations, tol", [(jnp.float64, 40, TOL64), (jnp.float32, 10, TOL32), (jnp.float64, 10, TOL32)])
def test_kernel_finds_every_counterexample_hit(dtype, iterations, tol):
    """`tubejax.intersect` (float32 and float64) on every claim counterexample."""
    o, d, c, r = cases(*CLAIM_FILES)
    hit = run("bisection", dtype, iterations, o, d, c, r)
    err = errors(hit.hit, hit.distance, truth(CLAIM_FILES), size(c, r))
    assert np.all(err < tol), err


def test_kernel_finds_the_near_double_root_hit_in_float64():
    """The float64 floor (`G_FLOOR_FLOAT64`): the hit next to two roots of g 3e-8 apart. Not
    asserted in float32: the dip of g between the roots (~1e-16) is far below float32
    rounding of g (~1e-7), so whether float32 sees it is a matter of rounding (JAX jitted,
    JAX eager and GLSL differ at 10 halvings; the interval then merges across the dip)."""
    names = (NEAR_DOUBLE,)
    o, d, c, r = cases(*names)
    hit = run("bisection", jnp.float64, 40, o, d, c, r)
    err = errors(hit.hit, hit.distance, truth(names), size(c, r))
    assert np.all(err < TOL64), err


@pytest.mark.parametrize("method, iterations", [("newton", 40), ("itp", 40), ("quartic", 40)])
def test_split_methods_find_every_counterexample_hit(method, iterations):
    """The same pipeline with the other root finders and the closed-form g, float64."""
    o, d, c, r = cases(*CLAIM_FILES)
    hit = run(method, jnp.float64, iterations, o, d, c, r)
    err = errors(hit.hit, hit.distance, truth(CLAIM_FILES), size(c, r))
    assert np.all(err < TOL64), err


@pytest.mark.parametrize("dtype, iterations, tol", [(jnp.float64, 40, TOL64), (jnp.float32, 10, TOL32)])
def test_cubic_method_finds_every_counterexample_hit(dtype, iterations, tol):
    """The default `cubic` method on the same geometry given as cubic Bezier segments (degree
    elevation: g of degree 6 with the same values)."""
    o, d, c, r = cases(*CLAIM_FILES)
    hit = run("cubic", dtype, iterations, o, d, elevate(c), elevate(r[..., None])[..., 0])
    err = errors(hit.hit, hit.distance, truth(CLAIM_FILES), size(c, r))
    assert np.all(err < tol), err


def test_hermite_conversion_is_the_same_curve():
    """The reference's Hermite form of a quadratic piece equals the cubic method's Bezier form
    (`hermite_to_bezier`) of the elevated piece: the comparison above is of one geometry."""
    _, _, c, r = cases(*CLAIM_FILES)
    seg = hermite(c, r)
    np.testing.assert_allclose(np.asarray(hermite_to_bezier(seg.p0, seg.m0, seg.p1, seg.m1)).swapaxes(0, 1), elevate(c), atol=1e-12)


CUBIC_FILE = "root_claims_cubic_miss.npz"


def cubic_cases():
    """Truly cubic segments (cubic Bezier controls) where the paper's scheme alone misses the
    hit (found by experiments/kernel_repair.py), with their `tubejax.reference` hits."""
    with np.load(DATA / CUBIC_FILE) as z:
        o, d, c, r = (np.asarray(z[k], np.float64) for k in ("origin", "direction", "control", "control_radius"))
    if CUBIC_FILE not in _REF:
        seg = reference.Segments(c[:, 0], 3 * (c[:, 1] - c[:, 0]), c[:, 3], 3 * (c[:, 3] - c[:, 2]), r[:, 0], 3 * (r[:, 1] - r[:, 0]), r[:, 3], 3 * (r[:, 3] - r[:, 2]))
        _REF[CUBIC_FILE] = reference.intersect_pairs(o, d, seg, samples=4097)
    return (o, d, c, r), np.linalg.norm(c[:, 3] - c[:, 0], axis=1) + np.abs(r).max(1), _REF[CUBIC_FILE]


@pytest.mark.parametrize("dtype, iterations, tol", [(jnp.float64, 40, TOL64), (jnp.float32, 8, TOL32)])
def test_cubic_method_finds_the_truly_cubic_hits(dtype, iterations, tol):
    """The default method at its default 8 halvings (float32) and at 40 (float64)."""
    args, scale, ref = cubic_cases()
    hit = run("cubic", dtype, iterations, *args)
    err = errors(hit.hit, hit.distance, ref, scale)
    assert np.all(err < tol), err


def test_cubic_paper_scheme_misses_them():
    """The paper's scheme fails on cubic pieces as on quadratic ones: the same pipeline with
    its per-interval minimum (`extremes=paper_extremes`) is off by more than 1e-3 of the size
    on every case of the file, where the kernel's strategy is within 1e-6 (above)."""
    from tubejax.kernel import intersect, paper_extremes

    args, scale, ref = cubic_cases()
    f = jax.jit(jax.vmap(lambda *a: intersect(*a, iterations=40, extremes=paper_extremes)))
    hit = f(*(jnp.asarray(x, jnp.float64) for x in args))
    assert np.all(errors(hit.hit, hit.distance, ref, scale) > 1e-3)
