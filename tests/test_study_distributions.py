"""Case distributions and the adversarial search of `tubejax.study`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tubejax.study import DISTRIBUTIONS, sample
from tubejax.study._certified import hg
from tubejax.study._adversarial import _seeds, margin, optimise, surrogate


@pytest.mark.parametrize("name", list(DISTRIBUTIONS))
def test_distribution(name):
    a = sample(name, jax.random.key(1), 512)
    b = sample(name, jax.random.key(1), 512)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y))  # deterministic in the key
        assert np.isfinite(np.asarray(x)).all() and np.asarray(x).dtype == np.float64
    assert a.control.shape == (512, 3, 3) and a.control_radius.shape == (512, 3)
    assert np.allclose(np.linalg.norm(np.asarray(a.direction), axis=1), 1.0)
    h, g = hg(a.origin, a.direction, a.control, a.control_radius)
    t = np.linspace(0.0, 1.0, 257)
    hits = np.mean([(np.polynomial.polynomial.polyval(t, gi) > 0).any() for gi in g])
    assert hits > 0.5  # rays are aimed at the tube: most meet it


def test_inside_origins_are_inside():
    """'inside' puts the ray origin within 0.95 r(t) of a curve point: f < 0 < -f_back there,
    so the kernel must take the exit point; check g > 0 somewhere with h - sqrt(g) < 0."""
    from tubejax.study._reference import _frame

    c = sample("inside", jax.random.key(2), 64)
    h, g = hg(c.origin, c.direction, c.control, c.control_radius)
    offset, scale = (np.asarray(x) for x in _frame()(c.origin, c.direction, c.control, c.control_radius))
    t = np.linspace(0, 1, 2001)
    P = np.polynomial.polynomial
    for i in range(64):
        gv = P.polyval(t, g[i])
        f = offset[i] / scale[i] + P.polyval(t, h[i]) - np.sqrt(np.maximum(gv, 0))
        assert np.any((gv > 0) & (f < 0))


def test_unknown_distribution():
    with pytest.raises(ValueError, match="unknown distribution 'nope'"):
        sample("nope", jax.random.key(0), 4)
    with pytest.raises(ValueError, match="positive"):
        sample("uniform", jax.random.key(0), 0)


@pytest.mark.slow
def test_soft_count_surrogate_is_smooth_and_counts():
    """The soft count is finite with a finite gradient, and for a case whose third
    derivative has one root in its one interval it counts about one."""
    theta0 = _seeds(jax.random.key(0), 1, ("axial", "hotroom"))
    v, g = jax.jit(jax.value_and_grad(surrogate))(theta0[0])
    assert np.isfinite(float(v)) and np.isfinite(np.asarray(g)).all()
    from test_study_certified import one_interval_case
    from tubejax.kernel import ray_space

    c = one_interval_case()
    q, r, *_ = ray_space(*(jnp.asarray(getattr(c, f)[0]) for f in ("origin", "direction", "control", "control_radius")))
    theta = jnp.concatenate([q.reshape(9), r])
    soft = float(jax.jit(surrogate, static_argnums=(1, 2, 3))(theta, "front3", "open", 96, 0.01))
    assert 0.5 < soft < 1.5  # one soft crossing (it is a surrogate: not exactly 1)


@pytest.mark.slow
def test_adversarial_margin_search():
    """optimistix BFGS on the root-pair margin from two seeds: never uphill (slow: compiles)."""
    theta0 = _seeds(jax.random.key(0), 1, ("axial", "hotroom"))
    v, g = jax.value_and_grad(margin)(theta0[0])
    assert np.isfinite(float(v)) and np.isfinite(np.asarray(g)).all()
    res = optimise(theta0, "front3", "any", max_steps=5)
    before = jax.vmap(lambda th: -margin(th, "front3", "any"))(theta0)
    assert np.all(np.asarray(res.value) >= np.asarray(before) - 1e-12)
