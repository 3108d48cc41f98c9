"""Counterexamples to the paper's claims (case files from the study) and what they do to
the kernel: `tubejax.intersect` against a dense float64 reference minimum of f."""

from pathlib import Path

import numpy as np
import pytest

from tubejax.study import count_cases, kernel_errors, load_cases
from tubejax.study._reference import _frame, reference_hit
from test_study_certified import one_interval_case

DATA = Path(__file__).resolve().parent / "data"


def labels(name):
    with np.load(DATA / name) as d:
        return [str(x) for x in d["label"]]


def test_counterexamples_violate_the_claims():
    """Certified counts of the saved counterexamples: each breaks the claim in its label,
    on an interval closed at both ends (g > 0 on all of [0, 1])."""
    c = load_cases(DATA / "root_claims_counterexamples.npz")
    res = count_cases(c.origin, c.direction, c.control, c.control_radius)
    for label, r in zip(labels("root_claims_counterexamples.npz"), res):
        (iv,) = r.intervals
        assert not iv.open0 and not iv.open1
        why = label.split(" | ")[0]
        if why == "front3>1":
            assert iv.count("front", 3) >= 2
        elif why == "front2>2":
            assert iv.count("front", 2) >= 3
        elif why == "back2>2":
            assert iv.count("back", 2) >= 3
        elif why == "front_middle_min":
            assert iv.kinds("front", 1) == ["fall", "rise", "fall"]
        else:
            raise AssertionError(f"unexpected label {label}")


def test_reference_on_a_known_hit():
    """Straight tube of radius 0.5 along y, ray along x at y = 0.2 from x = -5: the entry is
    at x = -0.5, distance 4.5. Kernel and reference agree to 1e-9."""
    e = kernel_errors(one_interval_case(), iterations=40, tol=1e-9)
    assert e["reference_distance"][0] == pytest.approx(4.5, abs=1e-9)
    assert e["kernel_distance"][0] == pytest.approx(4.5, abs=1e-9)
    assert not e["wrong"].any()


def test_kernel_miss_cases_break_claims_a_and_c():
    c = load_cases(DATA / "root_claims_kernel_miss.npz")
    for r in count_cases(c.origin, c.direction, c.control, c.control_radius):
        (iv,) = r.intervals
        assert (iv.open0, iv.open1) == (False, False)
        assert iv.count("front", 3) == 2 and iv.kinds("front", 1) == ["fall", "rise", "fall"]


@pytest.mark.xfail(
    strict=True,
    reason="claims (a)/(c) fail on intervals closed at both ends: f''' has 2 roots of the same end signs, "
    "interval_minimum finds no f''' root, leaves the two f'' roots unbracketed and misses the interior minimum "
    "(error ~0.1 of the segment scale). Fix: tubejax.study._proposed.interval_minimum_sampled (see README).",
)
def test_kernel_finds_the_hit_when_f3_has_two_roots():
    c = load_cases(DATA / "root_claims_kernel_miss.npz")
    e = kernel_errors(c, iterations=40, tol=1e-6)
    assert not e["wrong"].any(), e["error"]


def test_proposed_repair_finds_the_hit():
    import jax
    import jax.numpy as jnp

    from tubejax.study._proposed import intersect_distance

    c = load_cases(DATA / "root_claims_kernel_miss.npz")
    e = kernel_errors(c, iterations=40, tol=1e-6)
    assert (e["error"] > 1e-4).all()  # the kernel is far off (relative to the segment scale)
    args = [jnp.asarray(getattr(c, f)) for f in ("origin", "direction", "control", "control_radius")]
    hit, dist = jax.vmap(lambda o, d, cc, r: intersect_distance(o, d, cc, r, iterations=40))(*args)
    _, scale = _frame()(*args)
    assert np.asarray(hit).all()
    assert np.all(np.abs(np.asarray(dist) - e["reference_distance"]) / np.asarray(scale) < 1e-6)


@pytest.mark.xfail(
    strict=True,
    reason="g has two roots 3e-8 apart (a nearly tangent ray): in float64 f's derivatives are evaluated with g "
    "floored at G_FLOOR = 1e-12 (sized for float32) over a wide stretch of the first interval, their signs there "
    "are wrong and interval_minimum misses its minimum (error 0.056 of the scale). Not a root-count claim (the "
    "claims hold here). Fix: a float64 floor such as 1e-100 (test_float64_floor_finds_the_hit).",
)
def test_kernel_finds_the_hit_next_to_a_near_double_root_of_g():
    c = load_cases(DATA / "root_claims_g_near_double_root.npz")
    (res,) = count_cases(c.origin, c.direction, c.control, c.control_radius)
    assert [iv.count("front", 1) for iv in res.intervals] == [1, 0]  # the claims hold
    e = kernel_errors(c, iterations=40, tol=1e-6)
    assert not e["wrong"].any(), e["error"]


def test_reference_hit_needs_no_interval():
    hit, d, _ = reference_hit(np.zeros(3), np.array([-1.0, 0, 0, 0, 0]), 0.0, 1.0)
    assert not hit and d == np.inf


def test_float64_floor_finds_the_hit(monkeypatch):
    """The same case with the floor lowered to 1e-100 for float64 (g**2.5 stays a normal
    float64): the kernel's hit equals the reference. Shows the change the kernel needs."""
    import jax
    import jax.numpy as jnp

    import tubejax._intersect as kernel

    c = load_cases(DATA / "root_claims_g_near_double_root.npz")
    e = kernel_errors(c, iterations=40, tol=1e-6)
    monkeypatch.setattr(kernel, "G_FLOOR", 1e-100)
    args = [jnp.asarray(getattr(c, f)) for f in ("origin", "direction", "control", "control_radius")]
    hit = jax.jit(jax.vmap(lambda o, d, cc, r: kernel.intersect(o, d, cc, r, iterations=40)))(*args)
    _, scale = _frame()(*args)
    assert np.asarray(hit.hit).all()
    assert np.all(np.abs(np.asarray(hit.distance) - e["reference_distance"]) / np.asarray(scale) < 1e-6)
