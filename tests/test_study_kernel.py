"""Counterexamples to the paper's claims (case files from the study) and what they do to
the kernel: `tubejax.intersect` against a dense float64 reference minimum of f."""

from pathlib import Path

import numpy as np
import pytest

from tubejax.study import Cases, count_cases, kernel_errors, load_cases
from tubejax.study._reference import _frame, reference_hit
from test_study_certified import one_interval_case

DATA = Path(__file__).resolve().parent / "data"


def labels(name):
    with np.load(DATA / name) as d:
        return [str(x) for x in d["label"]]


@pytest.mark.parametrize("name", ["root_claims_counterexamples.npz", "root_claims_1e8_counterexamples.npz"])
def test_counterexamples_violate_the_claims(name):
    """Certified counts of the saved counterexamples (an early run's, and those of the 1e8-case
    run of `experiments/root_claims.py`): each breaks the claim in its label, on an interval
    closed at both ends (g > 0 on all of [0, 1])."""
    c = load_cases(DATA / name)
    keep = np.array([i for i, label in enumerate(labels(name)) if "wrong_hit" not in label])
    c = c.take(keep)
    res = count_cases(c.origin, c.direction, c.control, c.control_radius)
    for label, r in zip([labels(name)[i] for i in keep], res):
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
        elif why == "back_middle_min":
            assert iv.kinds("back", 1) == ["fall", "rise", "fall"]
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


def test_kernel_finds_the_hit_when_f3_has_two_roots():
    """Claims (a) and (c) fail here (f''' has 2 roots of the same end signs, f' runs
    fall-rise-fall): the kernel, whose candidates are the roots of P1 (no root-count claim),
    finds the hit (float64, 40 halvings, within 1e-6 of the segment scale)."""
    c = load_cases(DATA / "root_claims_kernel_miss.npz")
    e = kernel_errors(c, iterations=40, tol=1e-6)
    assert not e["wrong"].any(), e["error"]


def _distances(c, **kwargs):
    """`tubejax.kernel.intersect` (float64, 40 halvings) on the cases `c`, with `kwargs`:
    `(hit, distance, ray-space scale)`."""
    import jax
    import jax.numpy as jnp

    from tubejax.kernel import intersect

    args = [jnp.asarray(getattr(c, f)) for f in ("origin", "direction", "control", "control_radius")]
    hit = jax.jit(jax.vmap(lambda o, d, cc, r: intersect(o, d, cc, r, iterations=40, **kwargs)))(*args)
    return np.asarray(hit.hit), np.asarray(hit.distance), np.asarray(_frame()(*args)[1])


def test_paper_scheme_alone_misses_the_hit():
    """What the kernel's strategy changes, on the same cases: the same pipeline with the
    paper's per-interval minimum (`extremes=paper_extremes`) is off by more than 1e-4 of the
    segment scale, the kernel's `chord_extremes` within 1e-6."""
    from tubejax.kernel import chord_extremes, paper_extremes

    c = load_cases(DATA / "root_claims_kernel_miss.npz")
    e = kernel_errors(c, iterations=40, tol=1e-6)
    for extremes, check in ((paper_extremes, lambda err: err > 1e-4), (chord_extremes, lambda err: err < 1e-6)):
        hit, dist, scale = _distances(c, extremes=extremes)
        assert hit.all()
        err = np.abs(dist - e["reference_distance"]) / scale
        assert np.all(check(err)), (extremes.__name__, err)


def near_double_root():
    """The near-double-root case. Its end radius r2 < 0, which `load_cases` refuses for a
    tube; f sees r only as r^2 (a swept sphere of radius |r(t)|), so it is read as it is."""
    z = np.load(DATA / "root_claims_g_near_double_root.npz")
    return Cases(*(np.asarray(z[k], np.float64) for k in ("origin", "direction", "control", "control_radius")))


def test_kernel_finds_the_hit_next_to_a_near_double_root_of_g():
    """g has two roots 3e-8 apart (a nearly tangent ray); the claims hold. With g floored at
    the float32 floor (1e-12) the float64 kernel missed the minimum (error 0.056 of the
    scale, `test_float32_floor_in_float64_misses_the_hit`); with `G_FLOOR_FLOAT64` it finds it
    (float64, 40 halvings)."""
    c = near_double_root()
    (res,) = count_cases(c.origin, c.direction, c.control, c.control_radius)
    assert [iv.count("front", 1) for iv in res.intervals] == [1, 0]  # the claims hold
    e = kernel_errors(c, iterations=40, tol=1e-6)
    assert not e["wrong"].any(), e["error"]


def test_reference_hit_needs_no_interval():
    hit, d, _ = reference_hit(np.zeros(3), np.array([-1.0, 0, 0, 0, 0]), 0.0, 1.0)
    assert not hit and d == np.inf


def test_float32_floor_in_float64_misses_the_hit(monkeypatch):
    """The paper's scheme divides by powers of sqrt(g), floored per dtype (`g_floor`); with
    the float32 floor forced on float64 it is off by more than 1e-2 of the scale on the
    near-double-root case. The kernel's strategy evaluates no such quotient (no floor)."""
    import jax.numpy as jnp

    import tubejax._paper_scheme as paper
    from tubejax.constants import G_FLOOR, G_FLOOR_FLOAT64
    from tubejax.kernel import paper_extremes

    assert paper.g_floor(jnp.float64) == G_FLOOR_FLOAT64 and paper.g_floor(jnp.float32) == G_FLOOR
    c = near_double_root()
    e = kernel_errors(c, iterations=40, tol=1e-6)
    _, dist, scale = _distances(c, extremes=paper_extremes)
    assert np.all(np.abs(dist - e["reference_distance"]) / scale < 1e-6)
    monkeypatch.setattr(paper, "g_floor", lambda dtype: G_FLOOR)
    _, dist, scale = _distances(c, extremes=paper_extremes)
    assert np.all(np.abs(dist - e["reference_distance"]) / scale > 1e-2)


def test_kernel_on_the_1e8_runs_wrong_hit_cases():
    """Every case where the 1e8 run's kernel (before the guaranteed strategy) or its proposed
    repair was wrong, rays starting inside the tube included: the kernel (float64, 40
    halvings) is right on every one against the dense reference (which, like the kernel,
    returns the exit of the union of the piece's chords for a ray starting inside)."""
    name = "root_claims_1e8_counterexamples.npz"
    idx = np.array([i for i, label in enumerate(labels(name)) if "wrong_hit" in label])
    assert len(idx) > 20
    c = load_cases(DATA / name)
    e = kernel_errors(c.take(idx), iterations=40, tol=1e-6)
    assert not e["wrong"].any(), [(labels(name)[i], err) for i, err in zip(idx[e["wrong"]], e["error"][e["wrong"]])]
