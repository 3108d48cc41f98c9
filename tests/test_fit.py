"""Fitting Hermite tubes to polylines (tubejax.fit): accuracy against independent references.

The independent check (`dense_errors`) samples every returned segment densely with
`tubejax.hermite_eval` in float64 numpy, never the fitter's projection or measure:
the distance of a point to the nearest sample exceeds its true distance to the curve by at
most half the largest gap between neighbouring samples, which is the slack allowed.
"""

import warnings

import numpy as np
import pytest

from tubejax import Polylines, cli, flows, hermite_eval, io
from tubejax import fit as F

SAMPLES = 2000  # per segment, for the independent check


def chains(tubes):
    """Segment index arrays, one per chain of segments sharing their node (by node index)."""
    seg = np.asarray(tubes.segments)
    out, cur = [], [0]
    for k in range(1, len(seg)):
        if seg[k, 0] == seg[k - 1, 1]:
            cur.append(k)
        else:
            out.append(cur)
            cur = [k]
    out.append(cur)
    return out


def dense_errors(result, polylines):
    """Per polyline: (distance, radius error, distance slack, radius slack), each per point.

    The tubes' segments are taken in order, `result.segments_per_tube` of them per polyline
    (a baseline may store two nodes per segment, so chains are not found by shared nodes).
    """
    tubes = result.tubes
    pos, tan = np.asarray(tubes.position, np.float64), np.asarray(tubes.tangent, np.float64)
    rad, rtan = np.asarray(tubes.radius, np.float64), np.asarray(tubes.radius_tangent, np.float64)
    seg = np.asarray(tubes.segments)
    counts = np.asarray(result.segments_per_tube)
    assert counts.sum() == len(seg) and len(counts) == len(polylines)
    t = np.linspace(0.0, 1.0, SAMPLES + 1)
    out = []
    for c, p, r in zip(np.split(np.arange(len(seg)), np.cumsum(counts)[:-1]), polylines.points, polylines.radii()):
        curve = np.concatenate([hermite_eval(pos[seg[k, 0]], tan[seg[k, 0]], pos[seg[k, 1]], tan[seg[k, 1]], t[:, None]) for k in c])
        radius = np.concatenate([hermite_eval(rad[seg[k, 0]], rtan[seg[k, 0]], rad[seg[k, 1]], rtan[seg[k, 1]], t) for k in c])
        gap = np.linalg.norm(np.diff(curve, axis=0), axis=1).max()
        rgap = np.abs(np.diff(radius)).max()
        d2 = ((p[:, None, :] - curve[None, :, :]) ** 2).sum(-1)
        j = d2.argmin(axis=1)
        out.append((np.sqrt(d2[np.arange(len(p)), j]), np.abs(r - radius[j]), 0.5 * gap, rgap))
    return out


def assert_within(result, polylines, taus):
    """Every input point within its tolerance, by the independent dense check."""
    for k, ((d, e, slack, rslack), tau) in enumerate(zip(dense_errors(result, polylines), taus)):
        assert np.all(d <= tau + slack), f"tube {k}: distance {d.max()} > tolerance {tau.min()} (+{slack:.2g})"
        assert np.all(e <= tau + rslack), f"tube {k}: radius error {e.max()} > tolerance {tau.min()} (+{rslack:.2g})"


def honest_chains(result):
    """Consecutive segments of a tube share their node: nodes = segments + tubes, no duplicates."""
    tubes = result.tubes
    seg = np.asarray(tubes.segments)
    cs = chains(tubes)
    assert len(cs) == len(result.nodes_per_tube)
    assert tubes.num_nodes == tubes.num_segments + len(cs) == result.num_nodes
    assert len(np.unique(seg)) == tubes.num_nodes


def hermite_input():
    """Points and radii sampled from an exactly-Hermite 3-node chain (40 per segment)."""
    p = np.array([[0, 0, 0], [1.0, 0.6, 0.2], [2.2, 0.1, -0.3]])
    tg = np.array([[1.0, 1.2, 0.0], [1.1, -0.5, -0.2], [0.9, -0.4, 0.5]])
    r = np.array([0.10, 0.16, 0.12])
    dr = np.array([0.05, 0.0, -0.04])
    t = np.linspace(0, 1, 41)[:-1]
    pts = np.concatenate([hermite_eval(p[i], tg[i], p[i + 1], tg[i + 1], t[:, None]) for i in range(2)] + [p[-1:]])
    rad = np.concatenate([hermite_eval(r[i], dr[i], r[i + 1], dr[i + 1], t) for i in range(2)] + [r[-1:]])
    return Polylines([pts], [rad]), p


def helix(n=120, turns=3.0):
    s = np.linspace(0, 2 * np.pi * turns, n)
    return Polylines([np.stack([np.cos(s), np.sin(s), 0.15 * s], axis=1)], [0.05 * (1 + 0.3 * np.sin(s / 2))])


@pytest.fixture(scope="module")
def tract():
    return flows.tractography(12, 600, seed=3)


def test_exact_hermite_input_within_a_tight_tolerance_and_its_node_count_at_a_loose_one():
    pl, nodes = hermite_input()
    # Curve extent ~2.3: 1e-4 is a relative 4e-5, well above float32 rounding. The nodes are
    # placed by a density guess, not at the input's knot, so a tight tolerance takes more
    # nodes than the input's 3, but never more than a third of its 81 points.
    r = F.fit(pl, 1e-4)
    assert r.within_tolerance, r.summary()
    assert_within(r, pl, F.tolerances(pl, 1e-4))
    honest_chains(r)
    assert r.num_nodes <= 27, r.summary()
    r = F.fit(pl, 1e-2)
    assert r.within_tolerance and r.num_nodes == 3, r.summary()  # the input's own node count
    assert_within(r, pl, F.tolerances(pl, 1e-2))


def test_tolerance_holds_on_every_point_independently(tract):
    for tol in (0.25, 1.0):
        r = F.fit(tract, tol)
        assert r.within_tolerance and r.points_above == 0, r.summary()
        assert r.max_distance <= tol
        assert_within(r, tract, F.tolerances(tract, tol))
        honest_chains(r)
        assert r.num_segments < tract.num_points - len(tract)  # it did reduce


def test_pieces_give_the_same_tubes_and_one_default_radius(tract, monkeypatch):
    # The fit works in pieces of about CHUNK_POINTS points; tubes are independent, so small
    # pieces give the same tubes, and a set without radii gets one default radius, not one
    # per piece (each piece's own bounding box would give another).
    from tubejax.fit import _reduce

    bare = Polylines(tract.points)
    whole = F.fit(bare, 0.25)
    monkeypatch.setattr(_reduce, "CHUNK_POINTS", 100)
    parts = F.fit(bare, 0.25)
    assert parts.within_tolerance and np.array_equal(parts.nodes_per_tube, whole.nodes_per_tube)
    np.testing.assert_array_equal(np.asarray(parts.tubes.position), np.asarray(whole.tubes.position))
    radius = np.asarray(parts.tubes.radius)
    np.testing.assert_allclose(radius, bare.default_radius(), rtol=1e-6)


def test_relative_tolerance_on_radius():
    pl = helix()
    r = F.fit(pl, 0.02, relative=True)  # 2% of the local radius: 1e-3 .. 1.3e-3 helix radii
    taus = F.tolerances(pl, 0.02, relative=True)
    np.testing.assert_allclose(taus[0], 0.02 * pl.radius[0])
    assert r.within_tolerance, r.summary()
    assert_within(r, pl, taus)


def test_helix_fewer_segments_than_catmull_rom_at_same_error():
    pl = helix(128)  # 3 turns, 43 points per turn
    tol = 1e-3  # helix radii
    fitted = F.fit(pl, tol)
    assert fitted.within_tolerance, fitted.summary()
    assert_within(fitted, pl, F.tolerances(pl, tol))
    honest_chains(fitted)
    every = F.catmull_rom_all(pl, tol)
    stride = F.catmull_rom_stride(pl, tol)
    assert every.within_tolerance and stride.within_tolerance
    assert_within(stride, pl, F.tolerances(pl, tol))
    # Catmull-Rom through all points has 127 segments (and error 0); the best subsampled
    # Catmull-Rom within the same tolerance is held back by its end segments (one-sided
    # tangents). The fit needs a small fraction of either (about 4 segments per turn).
    assert every.num_segments == 127 and stride.num_segments <= every.num_segments
    assert fitted.num_segments <= 0.25 * stride.num_segments, (fitted.num_segments, stride.num_segments)
    assert fitted.num_segments <= 24, fitted.summary()


def test_baselines_meet_the_tolerance(tract):
    tol = 0.5
    for fn in (F.catmull_rom_rdp, F.spline_fit, F.catmull_rom_stride):
        r = fn(tract, tol)
        assert r.within_tolerance, r.summary()
        assert_within(r, tract, F.tolerances(tract, tol))
    fitted = F.fit(tract, tol)
    assert fitted.num_segments < F.catmull_rom_rdp(tract, tol).num_segments


def test_rdp_keeps_corner_and_bounds_chord_distance():
    x = np.linspace(0, 1, 21)
    pts = np.concatenate([np.stack([x, 0 * x, 0 * x], 1), np.stack([1 + 0 * x[1:], x[1:], 0 * x[1:]], 1)])
    pts[5, 1] = 0.004  # within eps of the chord
    keep = F.rdp(pts, 0.01)
    assert list(keep) == [0, 20, 40]
    keep = F.rdp(pts, 0.001)
    assert 5 in keep


def test_measure_matches_independent_check(tract):
    r = F.fit(tract, 0.5)
    m = F.measure(r.tubes, tract, 0.5)
    for (d, e, slack, _), dm in zip(dense_errors(r, tract), m.distance):
        # measure's value is the distance to an actual curve point: never below the true
        # distance (>= dense - slack), and it refines beyond the dense samples (<= dense).
        assert np.all(dm <= d + 1e-9) and np.all(dm >= d - slack - 1e-9)


def test_never_above_tolerance_silently():
    pl = helix()
    # Out of rounds before the tolerance is met (here no fitting round at all; the first
    # guess of the node count is often right, so one round can be enough): the tube falls
    # back to Catmull-Rom through every point (exact at the points), and says so in `info`.
    r = F.fit(pl, 1e-3, max_rounds=0)
    assert r.within_tolerance and r.info["fallback_tubes"] == 1 and r.num_nodes == 120
    assert_within(r, pl, F.tolerances(pl, 1e-3))
    # A tolerance below float32 storage precision cannot be met: a warning, the summary and
    # `points_above` say so, and they count at least every point the independent check finds above.
    with pytest.warns(RuntimeWarning, match="ABOVE tolerance"):
        r = F.fit(pl, 1e-12, max_rounds=1)
    assert not r.within_tolerance and r.points_above > 0
    assert "WARNING" in r.summary()
    (d, e, slack, rslack), = dense_errors(r, pl)
    assert r.points_above >= int(((d > 1e-12 + slack) | (e > 1e-12 + rslack)).sum())
    # A zero tolerance on float32-exact points is met by Catmull-Rom through every point.
    rng = np.random.default_rng(0)
    pts = np.round(rng.normal(size=(100, 3)) * 8) / 8
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = F.fit(Polylines([pts], [np.full(100, 0.25)]), 0.0)
    assert r.within_tolerance and r.num_nodes == 100


def test_bad_tolerance():
    pl = helix(20)
    for tol in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="tolerance"):
            F.fit(pl, tol)


def test_cli_fit_then_render(tmp_path, tract, capsys):
    src = tmp_path / "tracts.csv"
    io.save_polylines(src, tract)
    out = tmp_path / "fit.npz"
    assert cli.main(["fit", str(src), "--tol", "0.5", "--out", str(out), "--no-cache", "--report", str(tmp_path / "r.json")]) == 0
    line = capsys.readouterr().out
    assert "all points within tolerance" in line and "600 points" in line
    tubes = io.load(out)
    assert tubes.num_segments < 600
    png = tmp_path / "fit.png"
    assert cli.main(["render", str(out), "--out", str(png), "--size", "48", "48"]) == 0
    from PIL import Image

    img = np.asarray(Image.open(png))
    assert img.shape == (48, 48, 3) and (img < 250).any()  # some tube pixels, not all background


def test_cli_fit_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("tube,x,y,z\n0,0,0,0\n")
    assert cli.main(["fit", str(bad), "--tol", "0.1", "--out", str(tmp_path / "o.npz"), "--no-cache"]) == 1
    assert "1 point" in capsys.readouterr().err


def test_rk4_streamline_of_rotation_is_a_circle():
    import jax.numpy as jnp

    steps, h = 200, 2 * np.pi / 200
    xs = np.asarray(flows.rk4(lambda x, t: jnp.stack([-x[1], x[0], jnp.ones_like(x[0])]), np.array([[1.0, 0.0, 0.0]]), h, steps))[0]
    ang = h * np.arange(steps + 1)
    exact = np.stack([np.cos(ang), np.sin(ang), ang], axis=1)
    # Fourth order: global error ~ h^4 (h = 0.031, h^4 = 1e-6); float32 or float64 alike.
    assert np.abs(xs - exact).max() < 2e-5


def test_flow_datasets_small():
    tr = flows.tractography(10, 500, seed=1)
    assert len(tr) == 10 and tr.num_points == 500 and tr.value is not None and tr.radius is None
    room = flows.hotroom(6, 6 * 43, seed=1)
    assert len(room) == 6 and room.radius is not None and room.value is not None
    assert all(np.all(r > 0) for r in room.radius)
    abc = flows.abc_streamlines(4, steps=50)
    assert len(abc) == 4 and all(len(p) == 51 for p in abc.points)


@pytest.mark.slow
def test_flow_datasets_sizes():
    tr = flows.tractography()
    assert len(tr) == 300 and tr.num_points == 15_000 and tr.value is not None
    room = flows.hotroom()
    assert len(room) == 722 and int((room.counts - 1).sum()) == 30_948
    assert room.radius is not None and room.value is not None


def test_measure_on_random_chains_with_corners_matches_dense_sampling():
    # Random chains (tangents as long as the chords: bends, no loops tighter than the 32
    # samples per segment resolve) and random points near them and at their nodes, plus a
    # polyline of straight segments (zero tangents: corners at the nodes, as DIPY's baseline
    # stores them): the measure is the distance to an actual curve point (never below the
    # dense 2000-sample distance minus its slack) and refines at least as far as that sampling.
    from tubejax import Tubes

    rng = np.random.default_rng(7)
    chains, polys = [], []
    for k in range(12):
        n = int(rng.integers(2, 7))
        pos = np.cumsum(rng.normal(size=(n, 3)), axis=0)
        tan = np.zeros((n, 3)) if k == 0 else rng.normal(size=(n, 3)) * 1.0
        chains.append((pos, tan))
        t = rng.uniform(0, 1, 40)
        seg = rng.integers(0, n - 1, 40)
        pts = np.stack([hermite_eval(pos[s], tan[s], pos[s + 1], tan[s + 1], tt) for s, tt in zip(seg, t)])
        pts = np.concatenate([pts + rng.normal(size=pts.shape) * 0.3, pos])  # nodes too: corner cases
        polys.append(pts)
    pl = Polylines(polys, [np.full(len(p), 0.1) for p in polys])
    counts = np.array([len(c[0]) for c in chains])
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    seg = np.concatenate([np.stack([s + np.arange(n - 1), s + np.arange(1, n)], 1) for s, n in zip(starts, counts)])
    tubes = Tubes.from_arrays(np.concatenate([c[0] for c in chains]), np.full(counts.sum(), 0.1), np.concatenate([c[1] for c in chains]), np.zeros(counts.sum()), seg, dtype=np.float64)
    m = F.measure(tubes, pl, 0.5)
    for (d, e, slack, _), dm in zip(dense_errors(m, pl), m.distance):
        assert np.all(dm <= d + 1e-9), float((dm - d).max())
        assert np.all(dm >= d - slack - 1e-9)
