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
    fall-rise-fall): with `sampled_minimum` on the closed-closed interval the kernel finds the
    hit (float64, 40 halvings, within 1e-6 of the segment scale)."""
    c = load_cases(DATA / "root_claims_kernel_miss.npz")
    e = kernel_errors(c, iterations=40, tol=1e-6)
    assert not e["wrong"].any(), e["error"]


def test_paper_scheme_alone_misses_the_hit():
    """What the repair changes, on the same cases: the paper's per-interval minimum alone
    (`paper_minimum`) is off by more than 1e-4 of the segment scale, the kernel's
    `interval_minimum` is within 1e-6."""
    import jax
    import jax.numpy as jnp

    from tubejax.study._proposed import intersect_distance

    c = load_cases(DATA / "root_claims_kernel_miss.npz")
    e = kernel_errors(c, iterations=40, tol=1e-6)
    args = [jnp.asarray(getattr(c, f)) for f in ("origin", "direction", "control", "control_radius")]
    _, scale = _frame()(*args)
    for paper, check in ((True, lambda err: err > 1e-4), (False, lambda err: err < 1e-6)):
        hit, dist = jax.vmap(lambda o, d, cc, r, paper=paper: intersect_distance(o, d, cc, r, iterations=40, paper=paper))(*args)
        assert np.asarray(hit).all()
        err = np.abs(np.asarray(dist) - e["reference_distance"]) / np.asarray(scale)
        assert np.all(check(err)), (paper, err)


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
    """The floor is what matters there: the same case with the float32 floor forced on
    float64 (`g_floor` patched) is off by more than 1e-2 of the scale."""
    import jax
    import jax.numpy as jnp

    import tubejax._intersect as kernel
    from tubejax._constants import G_FLOOR, G_FLOOR_FLOAT64

    assert kernel.g_floor(jnp.float64) == G_FLOOR_FLOAT64 and kernel.g_floor(jnp.float32) == G_FLOOR
    c = near_double_root()
    e = kernel_errors(c, iterations=40, tol=1e-6)
    monkeypatch.setattr(kernel, "g_floor", lambda dtype: G_FLOOR)
    args = [jnp.asarray(getattr(c, f)) for f in ("origin", "direction", "control", "control_radius")]
    hit = jax.jit(jax.vmap(lambda o, d, cc, r: kernel.intersect(o, d, cc, r, iterations=40)))(*args)
    _, scale = _frame()(*args)
    assert np.all(np.abs(np.asarray(hit.distance) - e["reference_distance"]) / np.asarray(scale) > 1e-2)


def _origin_inside(c, i, samples=20001):
    """Whether ray i starts inside its quadratic tube (dense float64 sampling)."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    basis = np.hstack([(1 - t) ** 2, 2 * t * (1 - t), t**2])
    q, r = basis @ np.asarray(c.control[i]), basis @ np.asarray(c.control_radius[i])
    return bool((np.linalg.norm(q - np.asarray(c.origin[i]), axis=1) - r).min() < 0)


def test_kernel_on_the_1e8_runs_wrong_hit_cases():
    """Cases where the 1e8 run's kernel (before the repair) or the proposed repair was wrong:
    the repaired kernel (float64, 40 halvings) is right against the dense reference on every
    one whose ray starts outside the tube; it is still wrong only where the ray starts inside
    (the pair kernel's exit search covers one interval: documented, `trace` follows union exits)."""
    name = "root_claims_1e8_counterexamples.npz"
    idx = np.array([i for i, label in enumerate(labels(name)) if "wrong_hit" in label])
    c = load_cases(DATA / name)
    e = kernel_errors(c.take(idx), iterations=40, tol=1e-3)
    inside = np.array([_origin_inside(c, i) for i in idx])
    assert (~inside).sum() > 10
    assert not e["wrong"][~inside].any(), [labels(name)[i] for i in idx[e["wrong"] & ~inside]]
