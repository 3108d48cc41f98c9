"""The JAX checker of `tubejax.study` against the certified counter, and its pieces."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tubejax.study import DISTRIBUTIONS, check_cases, count_cases, sample
from tubejax.study._cases import concat
from tubejax.study._checker import bernstein_variations, de_casteljau
from tubejax.study._certified import FUNCTIONS


@pytest.fixture(scope="module")
def mixed_cases():
    """2000 cases: 200 from each distribution (the trouble-seeking ones included)."""
    parts = [sample(name, jax.random.key(7), 200) for name in DISTRIBUTIONS]
    return concat([type(p)(*(np.asarray(x) for x in (p.origin, p.direction, p.control, p.control_radius))) for p in parts])


def test_checker_agrees_with_certified_counter(mixed_cases):
    """Where the checker's lower and upper bounds agree its counts equal the exact ones;
    where they do not, the exact counts lie between them. Few intervals are unsure."""
    c = mixed_cases
    chk = jax.tree_util.tree_map(np.asarray, check_cases(c))  # jax.vmap(check_case), jitted
    assert chk.lower.shape == (len(c), 3, 5) and chk.upper.shape == (len(c), 3, 3)
    exact = count_cases(c.origin, c.direction, c.control, c.control_radius)
    n_int = n_unsure = 0
    for i, res in enumerate(exact):
        slots = np.flatnonzero(chk.ok[i])
        assert len(slots) == len(res.intervals), i
        for k, iv in zip(slots, res.intervals):
            n_int += 1
            counts = [iv.count(b, o) for b, o in FUNCTIONS]
            assert chk.a[i, k] == pytest.approx(iv.t0, abs=1e-9) and chk.b[i, k] == pytest.approx(iv.t1, abs=1e-9)
            if chk.certain[i, k]:
                assert list(chk.lower[i, k]) == counts, (i, k)
            else:
                n_unsure += 1
                assert all(lo <= ex for lo, ex in zip(chk.lower[i, k], counts)), (i, k)
                assert counts[0] + counts[3] <= chk.upper[i, k, 0] and counts[1] + counts[4] <= chk.upper[i, k, 1] and counts[2] <= chk.upper[i, k, 2]
    assert n_int > 1500
    assert n_unsure / n_int < 0.02


def test_bernstein_bound_counts_planted_roots():
    """(t - .2)(t - .5)(t - .7)(t^2 + 1): three roots in (0, 1), a complex pair outside."""
    bound = jax.jit(bernstein_variations, static_argnums=3)
    p = np.polynomial.polynomial.polyfromroots([0.2, 0.5, 0.7])
    p = jnp.asarray(np.polynomial.polynomial.polymul(p, [1.0, 0.0, 1.0]))
    assert int(bound(p, 0.0, 1.0, 3)) == 3
    assert int(bound(p, 0.3, 0.6, 3)) == 1
    assert int(bound(p, 0.8, 1.0, 3)) == 0
    # Two roots 1e-4 apart stay counted (an upper bound never drops roots).
    q = jnp.asarray(np.polynomial.polynomial.polyfromroots([0.4, 0.4001]))
    assert int(bound(q, 0.0, 1.0, 0)) == 2


def test_de_casteljau_split_reproduces_polynomial():
    """Both halves of a Bernstein split evaluate to the same polynomial (independent check:
    numpy's Bernstein-free evaluation of the monomial form)."""
    from tubejax.study._checker import _to_bernstein

    c = np.array([0.3, -1.2, 0.5, 2.0])
    beta = _to_bernstein(3) @ c
    left, right = de_casteljau(jnp.asarray(beta), 0.3)
    u = np.linspace(0, 1, 7)
    bern = lambda b, x: sum(float(b[i]) * math.comb(3, i) * x**i * (1 - x) ** (3 - i) for i in range(4))  # noqa: E731
    p = np.polynomial.polynomial.polyval
    assert np.allclose([bern(left, x) for x in u], p(0.3 * u, c), atol=1e-12)
    assert np.allclose([bern(right, x) for x in u], p(0.3 + 0.7 * u, c), atol=1e-12)


def test_checker_is_not_fooled_on_tiny_intervals():
    """Regression: intervals 2e-5 wide where a global float64 evaluation of f''' gives noise
    (an earlier checker reported 0 roots with agreeing bounds; the truth is 1). Now each
    interval is either certain with the exact counts or marked uncertain."""
    from pathlib import Path

    from tubejax.study import load_cases

    c = load_cases(Path(__file__).resolve().parent / "data" / "root_claims_checker_regressions.npz")
    chk = jax.tree_util.tree_map(np.asarray, check_cases(c))
    for i, res in enumerate(count_cases(c.origin, c.direction, c.control, c.control_radius)):
        for k, iv in zip(np.flatnonzero(chk.ok[i]), res.intervals):
            assert iv.count("front", 3) == 1
            if chk.certain[i, k]:
                assert list(chk.lower[i, k]) == [iv.count(b, o) for b, o in FUNCTIONS]
