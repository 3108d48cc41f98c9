"""The certified counter of `tubejax.study`: hand-made cases with known counts, planted
polynomials that break the claims, backends and methods against each other, and checks
against an independent dense float64 sign count."""

import numpy as np
import pytest

from tubejax.study import Cases, count_cases, count_polys, ray_space_case
from tubejax.study._certified import IDENTICALLY_ZERO, count_general, hg
from tubejax.study._exact import FracPoly, backend

P = np.polynomial.polynomial


def dense_sign_changes(h, g, t0, t1, order, n=200001):
    """Independent reference: sign changes of f^(order) (closed-form float64) on (t0, t1)."""
    t = np.linspace(t0, t1, n)[1:-1]
    gv = P.polyval(t, g)
    s = np.sqrt(gv)
    d1, d2, d3 = P.polyder(g), P.polyder(g, 2), P.polyder(g, 3)
    g1, g2, g3 = P.polyval(t, d1), P.polyval(t, d2), P.polyval(t, d3)
    if order == 1:
        v = P.polyval(t, P.polyder(h)) - g1 / (2 * s)
    elif order == 2:
        v = 2 * h[2] - g2 / (2 * s) + g1**2 / (4 * gv * s)
    else:
        v = -g3 / (2 * s) + 3 * g1 * g2 / (4 * gv * s) - 3 * g1**3 / (8 * gv**2 * s)
    return int(np.sum(np.diff(np.sign(v)) != 0))


def one_interval_case():
    """Straight tube along y (radius 0.5) and a ray along x at y = 0.2: g > 0 exactly on
    (0.35, 0.85), one stationary point (the closest sphere centre, t = 0.6)."""
    return Cases(np.array([[-5.0, 0.2, 0.0]]), np.array([[1.0, 0.0, 0.0]]), np.array([[[0, -1, 0], [0, 0, 0], [0, 1, 0]]], float), np.array([[0.5, 0.5, 0.5]]))


def two_interval_case():
    """Arch y = 4t(1-t) (radius 0.1), ray along x at y = 0.5: g > 0 where |y - 0.5| < 0.1,
    i.e. on ((1-sqrt(.6))/2, (1-sqrt(.4))/2) and its mirror image; one root each."""
    return Cases(np.array([[-5.0, 0.5, 0.0]]), np.array([[1.0, 0.0, 0.0]]), np.array([[[-1, 0, 0], [0, 2, 0], [1, 0, 0]]], float), np.array([[0.1, 0.1, 0.1]]))


def three_root_case():
    """Ray-space case (found by sampling, rounded to 2 decimals): one open interval in
    which f' has three roots, minimum - maximum - minimum."""
    q = [[-0.23, 0.92, 0.32], [1.0, -0.4, 0.13], [-0.77, -0.44, -0.87]]
    return ray_space_case(np.array(q), np.array([0.9, 0.82, 0.57]))


def test_one_interval_one_root():
    (res,) = count_cases(*one_interval_case_args())
    (iv,) = res.intervals
    assert iv.open0 and iv.open1
    assert iv.t0 == pytest.approx(0.35, abs=1e-12) and iv.t1 == pytest.approx(0.85, abs=1e-12)
    assert iv.count("front", 1) == 1 and iv.kinds("front", 1) == ["rise"]
    (t, _), = iv.roots[("front", 1)]
    assert t == pytest.approx(0.6, abs=1e-9)


def one_interval_case_args():
    c = one_interval_case()
    return c.origin, c.direction, c.control, c.control_radius


def test_two_intervals():
    c = two_interval_case()
    (res,) = count_cases(c.origin, c.direction, c.control, c.control_radius)
    assert len(res.intervals) == 2
    a, b = res.intervals
    assert a.t0 == pytest.approx((1 - np.sqrt(0.6)) / 2, abs=1e-12)
    assert a.t1 == pytest.approx((1 - np.sqrt(0.4)) / 2, abs=1e-12)
    assert b.t0 == pytest.approx((1 + np.sqrt(0.4)) / 2, abs=1e-12)
    assert b.t1 == pytest.approx((1 + np.sqrt(0.6)) / 2, abs=1e-12)
    assert [iv.count("front", 1) for iv in res.intervals] == [1, 1]


def test_three_roots_middle_maximum():
    c = three_root_case()
    (res,) = count_cases(c.origin, c.direction, c.control, c.control_radius)
    (iv,) = res.intervals
    assert iv.open0 and iv.open1
    assert iv.kinds("front", 1) == ["rise", "fall", "rise"]
    h, g = hg(c.origin, c.direction, c.control, c.control_radius)
    assert dense_sign_changes(h[0], g[0], iv.t0, iv.t1, 1) == 3


def test_planted_polynomial_breaks_claim_b():
    """g = 1 and h with h' = (t-.1)(t-.3)(t-.6)(t-.9): f' has four roots in one interval,
    more than claim (b) allows; the counter must see all four."""
    bk = backend()
    q = bk.q
    h1 = bk.poly([1])
    for root in (q(1, 10), q(3, 10), q(6, 10), q(9, 10)):
        h1 = h1 * bk.poly([-root, 1])
    h = bk.poly([0] + [c / (k + 1) for k, c in enumerate(h1.coeffs())])  # an antiderivative
    res = count_general(h, bk.poly([1]), bk)
    (iv,) = res.intervals
    assert (iv.t0, iv.t1, iv.open0, iv.open1) == (0.0, 1.0, False, False)
    assert iv.count("front", 1) == 4
    assert [t for t, _ in iv.roots[("front", 1)]] == pytest.approx([0.1, 0.3, 0.6, 0.9], abs=2**-30)
    assert iv.kinds("front", 1) == ["fall", "rise", "fall", "rise"]


def test_planted_close_roots_are_not_merged():
    """Two roots of f' 1e-12 apart (far below float32 and any sampling grid) are two."""
    bk = backend()
    q = bk.q
    eps = q(1, 10**12)
    h1 = bk.poly([-q(1, 2), 1]) * bk.poly([-q(1, 2) - eps, 1])
    h = bk.poly([0] + [c / (k + 1) for k, c in enumerate(h1.coeffs())])
    (iv,) = count_general(h, bk.poly([1]), bk).intervals
    assert iv.count("front", 1) == 2


def test_identically_zero_derivative():
    """A straight tube of constant radius seen along its axis: f'' and f''' vanish."""
    c = ray_space_case(np.array([[[0, 0.1, 0], [1, 0.1, 0], [2, 0.1, 0]]], float), np.array([[0.5, 0.5, 0.5]]))
    (res,) = count_cases(c.origin, c.direction, c.control, c.control_radius)
    (iv,) = res.intervals
    assert iv.count("front", 1) == 0
    assert iv.count("front", 3) == IDENTICALLY_ZERO


def random_ray_space(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 3, 3))
    r = np.abs(rng.normal(size=(n, 3))) * rng.choice([0.3, 1.0, 3.0], size=(n, 1))
    q[:, :, 1:] *= rng.choice([0.1, 0.5, 1.0], size=(n, 1, 1))
    return ray_space_case(q, r)


def test_against_dense_sampling():
    """Counts equal the sign changes of a dense float64 grid (independent formulas) wherever
    roots are at least 1e-3 apart and away from the ends (so the grid cannot miss them)."""
    c = random_ray_space(60, 1)
    h, g = hg(c.origin, c.direction, c.control, c.control_radius)
    compared = 0
    for i, res in enumerate(count_cases(c.origin, c.direction, c.control, c.control_radius)):
        for iv in res.intervals:
            for order in (1, 2, 3):
                ts = sorted(t for t, _ in iv.roots[("front", order)])
                pts = [iv.t0] + ts + [iv.t1]
                if min(np.diff(pts), default=1) < 1e-3:
                    continue
                assert dense_sign_changes(h[i], g[i], iv.t0, iv.t1, order) == len(ts), (i, order)
                compared += 1
    assert compared > 100


def test_methods_and_backends_agree():
    c = random_ray_space(40, 2)
    h, g = hg(c.origin, c.direction, c.control, c.control_radius)
    for i in range(len(h)):
        auto = same_counts(count_polys(h[i], g[i]))
        assert same_counts(count_polys(h[i], g[i], method="sturm")) == auto
        if i < 6:  # the pure-Python fallback is slow
            assert same_counts(count_polys(h[i], g[i], exact="fractions")) == auto


def same_counts(res):
    """Counts and kinds exactly, interval ends to 1e-14 (they are rounded to float64)."""
    out = []
    for d in res.as_dict()["intervals"]:
        out.append({k: (round(v, 14) if k in ("t0", "t1") else v) for k, v in d.items()})
    return out


def test_rolle_and_parity():
    """Theorems any correct count obeys: Rolle (n_{k+1} >= n_k - 1 on an interval) and, on
    an interval with both ends open, an odd number of front f' roots counted by sign change
    (f' runs from -inf to +inf)."""
    c = random_ray_space(80, 3)
    for res in count_cases(c.origin, c.direction, c.control, c.control_radius):
        for iv in res.intervals:
            n1, n2, n3 = (iv.count("front", k) for k in (1, 2, 3))
            if min(n1, n2, n3) < 0:
                continue
            assert n2 >= n1 - 1 and n3 >= n2 - 1
            if iv.open0 and iv.open1:
                changes = sum(k != "touch" for k in iv.kinds("front", 1))
                assert changes % 2 == 1


def test_fracpoly_arithmetic():
    a = FracPoly([1, 2, 3])
    b = FracPoly([0, 1])
    qq, rr = divmod(a * b + 5, b)
    assert (qq * b + rr).coeffs() == (a * b + 5).coeffs()
    assert a(FracPoly([1, 1])).coeffs() == [6, 8, 3]  # composition a(1 + t)
    assert (a * a).gcd(a).coeffs() == [c / 3 for c in a.coeffs()]


def test_bad_input():
    with pytest.raises(ValueError, match="3 and g 5"):
        count_polys(np.zeros(2), np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        count_polys(np.array([0, np.nan, 0]), np.ones(5))
    with pytest.raises(ValueError, match="vanishes identically"):
        count_polys(np.zeros(3), np.zeros(5))
    with pytest.raises(ValueError, match="unknown method"):
        count_polys(np.zeros(3), np.ones(5), method="float")
    with pytest.raises(ValueError, match="direction of case 0 is zero"):
        count_cases(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3, 3)), np.ones((1, 3)))
