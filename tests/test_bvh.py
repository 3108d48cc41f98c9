"""The BVH: its build (every piece once, boxes that hold what they claim, tight piece boxes)
and `trace` through it against the brute force (`accel="none"`) on random scenes, rays
from inside tubes, grazing rays, near > 0, rays that hit nothing, buffer overflow."""

import numpy as np
import pytest

from tubejax import Tubes, datasets, orbit_camera, trace
from tubejax._bvh import BUILDERS, BVH_EMPTY, build_bvh, piece_bounds, piece_capsules
from tubejax._traverse import capsule_entry, capsule_meets
from tubejax._trace import tube_bvh, tube_pieces
from tubejax.methods import METHODS


def _subtree_pieces(bvh, node, out):
    """Pieces below `node`, and check every inner child box holds its node's child boxes."""
    kids = np.asarray(bvh.child[node])
    for j, k in enumerate(kids):
        if k == BVH_EMPTY:
            continue
        if k >= 0:
            lo, hi = np.asarray(bvh.lower[node, j]), np.asarray(bvh.upper[node, j])
            used = np.asarray(bvh.child[k]) != BVH_EMPTY
            assert np.all(np.asarray(bvh.lower[k])[used] >= lo) and np.all(np.asarray(bvh.upper[k])[used] <= hi)
            _subtree_pieces(bvh, int(k), out)
        else:
            out.append((node, j, -1 - int(k)))
    return out


@pytest.fixture(scope="module")
def furball():
    return datasets.furball(n_tubes=6, n_segments=300, seed=3)


@pytest.mark.parametrize("builder", BUILDERS)
@pytest.mark.parametrize("width", [2, 4, 8])
def test_every_piece_once_in_a_box_that_holds_it(furball, builder, width):
    pieces = tube_pieces(furball, "cubic")
    lo, hi = piece_bounds(np.asarray(pieces.control), np.asarray(pieces.control_radius))
    bvh = build_bvh(lo, hi, builder=builder, width=width)
    found = _subtree_pieces(bvh, 0, [])
    ids = sorted(p for _, _, p in found)
    assert ids == list(range(len(lo)))
    for node, j, p in found:
        assert np.all(np.asarray(bvh.lower[node, j]) <= lo[p]) and np.all(np.asarray(bvh.upper[node, j]) >= hi[p])
    assert bvh.width == width and bvh.depth >= np.log(len(lo)) / np.log(width)
    # Every node but the root is some node's child, once.
    inner = np.asarray(bvh.child)[np.asarray(bvh.child) >= 0]
    assert sorted(inner) == list(range(1, bvh.child.shape[0]))


def test_single_piece_and_bad_input():
    bvh = build_bvh(np.zeros((1, 3)), np.ones((1, 3)))
    assert bvh.child.shape == (1, 4) and int(bvh.child[0, 0]) == -1 and np.all(np.asarray(bvh.child[0, 1:]) == BVH_EMPTY)
    with pytest.raises(ValueError, match="builder"):
        build_bvh(np.zeros((2, 3)), np.ones((2, 3)), builder="octree")
    with pytest.raises(ValueError, match="at least one piece"):
        build_bvh(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="shape"):
        build_bvh(np.zeros((2, 2)), np.ones((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        build_bvh(np.array([[0.0, 0, np.nan]]), np.ones((1, 3)))


@pytest.mark.parametrize("method", ["cubic", "bisection"])
def test_piece_bounds_are_tight_and_conservative(furball, method):
    """Against dense float64 sampling of the swept sphere's extent x_k(t) +/- r(t)."""
    pieces = tube_pieces(furball, method)
    c = np.asarray(pieces.control, np.float64)
    r = np.asarray(pieces.control_radius, np.float64)
    lo, hi = piece_bounds(c, r)
    t = np.linspace(0, 1, 4001)
    k = c.shape[1] - 1
    from math import comb

    basis = np.stack([comb(k, i) * t**i * (1 - t) ** (k - i) for i in range(k + 1)], -1)
    x = np.einsum("tk,skd->std", basis, c)
    rr = np.abs(basis @ r.T).T[..., None]
    smin, smax = (x - rr).min(1), (x + rr).max(1)
    assert np.all(lo <= smin) and np.all(hi >= smax)
    scale = np.abs(c).max() + 1.0
    np.testing.assert_allclose(lo, smin, atol=1e-5 * scale)  # tight: the exact extrema
    np.testing.assert_allclose(hi, smax, atol=1e-5 * scale)


def _bezier_points(c, r, t):
    """Points x(t) and radii r(t) of Bezier pieces `c (S,K,3)`, `r (S,K)` at `t (T,)`."""
    from math import comb

    k = c.shape[1] - 1
    basis = np.stack([comb(k, i) * t**i * (1 - t) ** (k - i) for i in range(k + 1)], -1)
    return np.einsum("tk,skd->std", basis, c), np.abs(np.einsum("tk,sk->st", basis, r))


@pytest.mark.parametrize("method", ["cubic", "bisection"])
@pytest.mark.parametrize("count", [1, 2, 4])
def test_chord_capsules_hold_the_tube(furball, method, count):
    """Every sampled sphere of the tube lies inside one of its piece's capsules (float64
    distance to the chord segment plus its radius <= reach), and the reach is tight to
    within the chord deviation of a straight tube (the capsules are no looser than needed)."""
    pieces = tube_pieces(furball, method)
    c, r = np.asarray(pieces.control, np.float64), np.asarray(pieces.control_radius, np.float64)
    a, e, reach = piece_capsules(c, r, count)
    assert a.shape == (len(c), count, 3) and reach.shape == (len(c), count)
    t = np.linspace(0, 1, 801)
    x, rr = _bezier_points(c, r, t)
    part = np.minimum((t * count).astype(int), count - 1)  # the capsule of each sample
    aa, ee = a[:, part], e[:, part]
    u = np.clip(np.sum((x - aa) * ee, -1) / np.sum(ee * ee, -1), 0, 1)
    dist = np.linalg.norm(x - aa - u[..., None] * ee, axis=-1)
    assert np.all(dist + rr <= reach[:, part] * (1 + 1e-12))
    # Tight where the curve is: the reach exceeds the sampled extent by at most the
    # control points' own deviation.
    extent = np.zeros_like(reach)
    np.maximum.at(extent, (slice(None), part), dist + rr)
    assert np.median(reach / extent) < 1.0 + 0.5 / count
    with pytest.raises(ValueError, match="power of two"):
        piece_capsules(c, r, 3)


def test_capsule_meets_against_sampled_distance():
    """The line's distance to a segment, from dot products, against the float64 minimum
    over dense samples of both, for random lines and segments (including segments along
    the line and degenerate ones)."""
    rng = np.random.default_rng(1)
    n = 400
    o, d = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    a, e = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    e[:20] = d[:20] * rng.uniform(0.1, 2, (20, 1))  # along the line
    e[20:40] = 0.0  # a point
    u = np.linspace(0, 1, 201)
    best = np.empty(n)
    for i in range(n):
        seg = a[i] + u[:, None] * e[i]
        w = seg - o[i]
        perp = w - np.sum(w * d[i], -1)[:, None] * d[i]  # exact closest points on the line
        best[i] = np.min(np.linalg.norm(perp, axis=-1))
    for reach, want in ((best * 1.01, True), (best * 0.98, False)):
        got = capsule_meets(o, d, a, e, reach, xp=np)
        assert np.all(got == want)
    got32 = capsule_meets(o.astype(np.float32), d.astype(np.float32), a.astype(np.float32), e.astype(np.float32), (best * 1.01).astype(np.float32), xp=np)
    assert np.all(got32)


def test_capsule_entry_against_sampled_line():
    """Where a line enters a capsule, against the first of dense float64 samples of the
    line within the reach of the segment: never later (a lower bound on any hit on a tube
    the capsule holds), within its slack and margin of it, inf only where no sample is
    inside; lines across, along and grazing segments, and point capsules. In float32 far
    from the origin too, against the same geometry rounded to float32."""
    rng = np.random.default_rng(2)
    n = 400
    a = rng.normal(size=(n, 3))
    e = rng.normal(size=(n, 3)) * rng.uniform(0.01, 2.0, (n, 1))
    e[:20] = 0.0  # a point
    reach = rng.uniform(0.05, 0.5, n)
    target = a + rng.uniform(0, 1, (n, 1)) * e + rng.normal(size=(n, 3)) * reach[:, None] * 0.7
    d = rng.normal(size=(n, 3))
    d[20:40] = e[20:40] + 1e-9  # along the segment
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = target - 4.0 * d
    s = np.linspace(0.0, 8.0, 4001)  # spacing 0.002

    def first_inside(o, d, a, e, reach):
        pts = o[:, None] + s[None, :, None] * d[:, None]
        ee = np.maximum(np.sum(e * e, -1), 1e-300)[:, None]
        u = np.clip(np.sum((pts - a[:, None]) * e[:, None], -1) / ee, 0, 1)
        inside = np.linalg.norm(pts - a[:, None] - u[..., None] * e[:, None], axis=-1) <= reach[:, None]
        return np.where(inside.any(1), s[np.argmax(inside, 1)], np.inf)

    for shift, dtype in ((0.0, np.float64), (1000.0, np.float32)):
        args = [x.astype(dtype) for x in (o + shift, d, a + shift, e, reach)]
        want = first_inside(*(x.astype(np.float64) for x in args))
        got = capsule_entry(*args, xp=np).astype(np.float64)
        hit = np.isfinite(want)
        assert 0.5 < hit.mean() < 1.0  # a mix of lines that meet and miss
        assert np.all(got[hit] <= want[hit]), dtype  # -inf (no bound) included
        assert np.all(np.isfinite(got[~hit]) == False)  # noqa: E712 - a miss never bounds
        bounded = hit & np.isfinite(got)
        assert bounded[40:].sum() > 0.95 * hit[40:].sum()  # only lines along a segment go unbounded
        # Within the slack (1% of the reach), the 1e-3 margin at a graze and the spacing.
        gap = (want[bounded] - got[bounded]) / reach[bounded]
        assert np.median(gap) < 0.02 and np.all(gap < 0.06 + 2.5e-3 / reach[bounded]), dtype


@pytest.mark.parametrize("method", [m if m in ("cubic", "bisection") else pytest.param(m, marks=pytest.mark.slow) for m in sorted(METHODS)])
def test_line_meets_tube_never_drops_a_hit(furball, method):
    """The prefilter against each method's kernel (it searches the knots with bisection
    whatever the method's root finder; the methods other than the default and the paper's
    are `slow`: a kernel compile each) on random and grazing rays (tangent to a sampled
    sphere of the tube at 1 - 1e-4 to 1 + 1e-4 of its radius), float32: every pair the
    kernel hits passes it, and it rejects most of the pairs that miss (not asserted for
    sphere tracing, whose misses include pairs whose line meets the tube)."""
    import jax
    import jax.numpy as jnp

    from tubejax._traverse import line_meets_tube
    from tubejax.methods import get_method

    m = get_method(method)
    pieces = tube_pieces(furball, method)
    c = np.asarray(pieces.control, np.float64)
    r = np.asarray(pieces.control_radius, np.float64)
    rng = np.random.default_rng(4)
    n = 6000
    k = rng.integers(0, len(c), n)
    from math import comb

    deg, t = c.shape[1] - 1, rng.uniform(0, 1, n)
    basis = np.stack([comb(deg, i) * t**i * (1 - t) ** (deg - i) for i in range(deg + 1)], -1)
    x, rad = np.einsum("nk,nkd->nd", basis, c[k]), np.abs(np.einsum("nk,nk->n", basis, r[k]))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    side = np.cross(d, rng.normal(size=(n, 3)))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    scale = np.where(np.arange(n) < n // 2, rng.uniform(1 - 1e-4, 1 + 1e-4, n), rng.uniform(0, 3, n))  # grazing, then anything
    o = (x + side * (rad * scale)[:, None] - 3 * d).astype(np.float32)
    d = d.astype(np.float32)
    ctrl, crad = jnp.asarray(c[k], jnp.float32), jnp.asarray(r[k], jnp.float32)
    hit = np.asarray(jax.jit(jax.vmap(lambda o, d, c, rr: m.intersect(o, d, c, rr, iterations=m.default_iterations).hit))(o, d, ctrl, crad))
    meets = np.asarray(jax.jit(jax.vmap(lambda o, d, c, rr: line_meets_tube(o, d, c, rr, m.default_iterations)))(o, d, ctrl, crad))
    assert 0.2 < hit.mean() < 0.8
    assert np.all(meets[hit])
    if method != "sphere_tracing":
        assert np.mean(meets[~hit]) < 0.2


def test_set_up_is_cached_by_content(furball):
    """A set traced again (or an equal copy of it) reuses its set-up and BVH and gives the
    same answers; a changed set gets its own (checked against the brute force); at most
    `SETUP_CACHE` sets are kept."""
    import equinox as eqx
    import jax

    import tubejax._trace as T

    T._setups.clear()
    o, d = _rays(furball)
    st = {}
    first = trace(o, d, furball, stats=st)
    assert "build_seconds" in st and len(T._setups) == 1
    st = {}
    copy = jax.tree_util.tree_map(lambda x: np.array(x), furball)
    again = trace(o, d, copy, stats=st)
    assert "build_seconds" not in st and len(T._setups) == 1  # the same content: no new build
    for field in ("hit", "distance", "segment", "t", "normal"):
        np.testing.assert_array_equal(getattr(first, field), getattr(again, field))
    thicker = eqx.tree_at(lambda t: t.radius, furball, furball.radius * 1.5)
    got = trace(o, d, thicker)
    assert len(T._setups) == 2 and got.hit.sum() > first.hit.sum()
    _assert_same(trace(o, d, thicker, accel="none"), got, thicker)
    for k in range(3):
        trace(o[:8], d[:8], eqx.tree_at(lambda t: t.radius, furball, furball.radius * (1.1 + 0.1 * k)))
    assert len(T._setups) == T.SETUP_CACHE
    # Methods of one piece kind share a set-up (bisection and quartic: quadratic pieces),
    # and `tube_bvh` uses trace's.
    from tubejax.methods import get_method

    shared = T.set_up(furball, get_method("bisection"), T.SPLIT_CONSTANT)
    assert T.set_up(furball, get_method("quartic"), T.SPLIT_CONSTANT) is shared
    assert T.set_up(furball, get_method("cubic"), T.SPLIT_CONSTANT) is not shared
    trace(o[:8], d[:8], furball)  # builds trace's BVH for the set
    built = T.set_up(furball, get_method("cubic"), T.SPLIT_CONSTANT).parts["bvh"]
    own = tube_bvh(furball)
    for field in ("lower", "upper", "child"):
        np.testing.assert_array_equal(np.asarray(getattr(built, field)), np.asarray(getattr(own, field)))


def _rays(tubes, seed=0):
    """Camera rays, rays from inside tubes, grazing rays, rays away from the set."""
    rng = np.random.default_rng(seed)
    cam = orbit_camera(tubes, angle=30, view="close", width=16, height=16)
    o, d = cam.rays(np.float64)
    pieces = tube_pieces(tubes, "cubic")
    c = np.asarray(pieces.control, np.float64)
    r = np.asarray(pieces.control_radius, np.float64)
    k = rng.integers(0, len(c), 100)
    t = rng.uniform(0, 1, 100)[:, None]
    s = 1 - t
    x = s**3 * c[k, 0] + 3 * s * s * t * c[k, 1] + 3 * s * t * t * c[k, 2] + t**3 * c[k, 3]
    dx = 3 * (s * s * (c[k, 1] - c[k, 0]) + 2 * s * t * (c[k, 2] - c[k, 1]) + t * t * (c[k, 3] - c[k, 2]))
    rad = (s**3 * r[k, 0] + 3 * s * s * t * r[k, 1] + 3 * s * t * t * r[k, 2] + t**3 * r[k, 3])[:, 0]
    inside_d = rng.normal(size=(100, 3))
    # Grazing: from far away along a direction u perpendicular to the tangent, passing the
    # curve point at r(t) (1 +/- 1e-3) in a direction n perpendicular to both.
    u = np.cross(dx, rng.normal(size=(100, 3)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    nrm = np.cross(u, dx)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    graze = x + nrm * (rad * (1 + rng.choice([-1e-3, 1e-3], 100)))[:, None]
    away_o = np.asarray(cam.eye)[None].repeat(20, 0)
    away_d = away_o - np.asarray(tubes.position, np.float64).mean(0)
    o = np.concatenate([o, x + 0.3 * rad[:, None] * rng.normal(size=(100, 3)) / 3, graze - 20 * u, away_o])
    d = np.concatenate([d, inside_d, u, away_d])
    return o.astype(np.float32), (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def _assert_same(a, b, tubes):
    assert np.array_equal(a.hit, b.hit)
    np.testing.assert_allclose(a.distance[a.hit], b.distance[a.hit], rtol=1e-5, atol=1e-6)
    diff = a.segment != b.segment
    # Different segments only where two pieces tie (joints: the shared node's sphere).
    assert diff.mean() < 0.01
    seg = np.asarray(tubes.segments)
    shared = [len(set(seg[i]) & set(seg[j])) > 0 for i, j in zip(a.segment[diff], b.segment[diff])]
    assert all(shared), "segments differ away from a joint"
    same = ~diff & a.hit
    # float32 rounding differs between batch shapes, so a bisection step may go the other
    # way: t within a final bracket, and the normal within what that moves it (|dn/dt| is
    # up to the sphere's speed over its radius, ~30 here).
    np.testing.assert_allclose(a.t[same], b.t[same], atol=2.0**-9)
    np.testing.assert_allclose(a.normal[same], b.normal[same], atol=2e-2)


def test_bvh_trace_equals_brute_force(furball):
    """The default method; the split methods through the BVH are checked against all
    pairs in tests/test_trace.py."""
    import tubejax._trace as T

    T._setups.clear()  # so the BVH is built here
    method = "cubic"
    o, d = _rays(furball)
    near = np.float32(0.05)
    brute = trace(o, d, furball, method=method, accel="none", near=near)
    stats = {}
    fast = trace(o, d, furball, method=method, near=near, stats=stats)
    _assert_same(brute, fast, furball)
    assert 0.3 < fast.hit.mean() < 0.95  # camera rays: a mix; inside rays: all hit
    assert fast.hit[256:356].all()  # rays from inside a tube leave it
    assert not fast.hit[-20:].any()  # rays away from the set
    assert stats["candidates"] > 0 and stats["build_seconds"] > 0
    # Every hit took a kernel run; the prefilter passes fewer than the resolve took.
    assert fast.hit.sum() <= stats["kernel_pairs"] < stats["taken"] <= stats["candidates"]
    # A prebuilt BVH (either builder) gives the same answers.
    for builder in BUILDERS:
        again = trace(o, d, furball, method=method, near=near, accel=tube_bvh(furball, method, builder=builder))
        _assert_same(brute, again, furball)


# Without the prefilter the resolve is a program of its own (a compile of the kernel): slow set.
@pytest.mark.parametrize("config", [{"PACKET_RAYS": 0}, {"TRACE_WORKERS": 1, "CAPSULES": 0}, {"PACKET_RAYS": 16, "LANES_PER_RAY": 1}, pytest.param({"PREFILTER": False, "CAPSULES": 2}, marks=pytest.mark.slow)])
def test_traversal_configurations_agree(furball, monkeypatch, config):
    """Per-ray traversal, one chunk at a time without chord capsules, small packets with a
    lane buffer that overflows (the chunk is halved), and no prefilter with two capsules
    give the default's answers exactly: they only change which candidates reach the
    kernel and when."""
    import tubejax._trace as T

    o, d = _rays(furball)
    want = trace(o, d, furball, near=np.float32(0.05), ray_chunk=1024)
    for k, v in config.items():
        monkeypatch.setattr(T, k, v)
    st = {}
    got = trace(o, d, furball, near=np.float32(0.05), ray_chunk=1024, stats=st)
    if not T.PREFILTER:
        assert st["kernel_pairs"] == st["taken"]
    for field in ("hit", "distance", "segment", "t", "normal", "color"):
        np.testing.assert_array_equal(np.asarray(getattr(want, field)), np.asarray(getattr(got, field)), err_msg=field)


def test_overflowing_candidates_split_the_chunk():
    """Rays along a grid of straight tubes meet every segment box of their row: more
    candidates than a chunk's buffer holds, so the chunk's rays are resolved in groups
    whose candidates fit (by packets; ray by ray, the chunk is halved and rerun)."""
    import tubejax._trace as T

    n, k = 8, 30  # 8 x 8 tubes of 30 segments along x
    yz = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2) * 0.45  # boxes overlap
    tubes = []
    for y, z in yz:
        p = np.stack([np.arange(k + 1.0), np.full(k + 1, y), np.full(k + 1, z)], 1)
        tubes.append(p)
    poly = Tubes.from_polylines(tubes, radius=0.25, dtype=np.float32)
    rng = np.random.default_rng(1)
    m = 1024
    o = np.stack([np.full(m, -1.0), rng.uniform(0, 3.2, m), rng.uniform(0, 3.2, m)], 1).astype(np.float32)
    d = np.tile(np.array([[1.0, 0.002, 0.001]], np.float32), (m, 1))
    stats = {}
    res = trace(o, d, poly, stats=stats)
    assert stats["candidates"] > T.CANDIDATES_PER_RAY * T.MIN_CHUNK  # more than one buffer
    brute = trace(o, d, poly, accel="none")
    _assert_same(brute, res, poly)
    T.PACKET_RAYS, packets = 0, T.PACKET_RAYS
    try:
        _assert_same(brute, trace(o, d, poly), poly)
    finally:
        T.PACKET_RAYS = packets


def test_accel_errors(furball):
    o = np.zeros((1, 3), np.float32)
    d = np.array([[1.0, 0, 0]], np.float32)
    with pytest.raises(ValueError, match="accel"):
        trace(o, d, furball, accel="octree")
    other = tube_bvh(datasets.helix(n_segments=4))
    with pytest.raises(ValueError, match="does not belong"):
        trace(o, d, furball, accel=other)


def test_near_skips_what_lies_before_it():
    p = np.stack([np.arange(5.0), np.zeros(5), np.zeros(5)], 1)
    tubes = Tubes.from_arrays(p, 0.25, np.tile([1.0, 0, 0], (5, 1)), dtype=np.float32)
    o = np.array([[1.0, 0.0, -3.0], [2.0, 0.0, -3.0]], np.float32)
    d = np.array([[0.0, 0.0, 1.0]] * 2, np.float32)
    for near in (0.0, 2.8):
        res = trace(o, d, tubes, near=near)
        want = 3.0 - 0.25 if near == 0 else 3.0 + 0.25  # past the entry: the exit (inside)
        np.testing.assert_allclose(res.distance, want, rtol=1e-5)
    res = trace(o, d, tubes, near=3.5)
    assert not res.hit.any()


def test_packet_slots_are_compact_packets():
    """Every ray gets its own lane, in increasing order; a packet holds at most `size` rays,
    all of one Morton cell; camera rays' packets are tight cones."""
    from tubejax._bvh import morton_codes
    from tubejax._trace import packet_slots

    tubes = datasets.furball(20, 2000, seed=0)
    cam = orbit_camera(tubes, view="far", width=96, height=64)
    o, d = cam.rays(np.float64)
    foot = o + np.sum((np.asarray(tubes.position).mean(0) - o) * d, 1, keepdims=True) * d
    codes = np.sort(morton_codes(foot, 10))
    for size in (16, 64):
        slots = packet_slots(codes, size)
        assert np.all(np.diff(slots) > 0)
        packet = slots // size
        assert np.bincount(packet).max() <= size
        # Some level of cells holds every packet within one cell, holds on average at most
        # half a packet, and no cell is split into more packets than its rays need.
        first = np.concatenate([[True], packet[1:] != packet[:-1]])
        starts = np.flatnonzero(first)
        ends = np.concatenate([starts[1:], [len(codes)]]) - 1
        ok = False
        for shift in range(0, 64, 3):
            cell = codes >> np.uint64(shift)
            _, counts = np.unique(cell, return_counts=True)
            if np.all(cell[starts] == cell[ends]) and len(codes) / len(counts) <= size / 2 and len(starts) == np.sum(-(-counts // size)):
                ok = True
        assert ok
        dd = d[np.argsort(morton_codes(foot, 10), kind="stable")]
        axis = np.zeros((packet.max() + 1, 3))
        np.add.at(axis, packet, dd)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        cos = np.ones(len(axis))
        np.minimum.at(cos, packet, np.sum(dd * axis[packet], 1))
        pixel = np.deg2rad(cam.fov_y) / cam.height
        assert np.degrees(np.arccos(cos.min())) < np.degrees(pixel * size)  # no packet spans the image
    assert packet_slots(np.zeros(0, np.uint64), 64).shape == (0,)


def test_packet_box_is_conservative():
    """For random packets of rays (camera-like bundles and scattered rays, direction signs
    mixed or not) and random boxes: wherever one ray's slab test meets a box beyond its
    near, the packet test does too; and it culls most boxes far from a tight bundle."""
    import jax.numpy as jnp

    from tubejax._traverse import packet_bounds, packet_box, ray_box, safe_inverse

    rng = np.random.default_rng(2)
    size, npk = 16, 64
    eye = rng.normal(size=(npk, 1, 3)) * 5
    spread = rng.choice([1e-3, 0.05, 1.0], (npk, 1, 1))
    d = rng.normal(size=(npk, 1, 3)) + spread * rng.normal(size=(npk, size, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = eye + rng.choice([0.0, 0.3], (npk, 1, 1)) * rng.normal(size=(npk, size, 3))
    near = rng.uniform(0, 2, (npk, size))
    active = rng.uniform(size=(npk, size)) < 0.8
    o, d, near, active = (a.reshape(npk * size, *a.shape[2:]).astype(np.float32) if a.dtype != bool else a.reshape(-1) for a in (o, d, near, active))
    inv = safe_inverse(jnp.asarray(d))
    bounds = packet_bounds(jnp.asarray(o), jnp.asarray(d), inv, jnp.asarray(near), jnp.asarray(active), size)
    centre = rng.normal(size=(200, 3)) * 6
    half = rng.uniform(0.05, 2, (200, 3))
    lo, hi = (centre - half).astype(np.float32), (centre + half).astype(np.float32)
    got = np.asarray(packet_box(jax_tree_expand(bounds), jnp.asarray(lo)[None], jnp.asarray(hi)[None]))  # (npk, 200)
    t_in, t_out = ray_box(jnp.asarray(o)[:, None], inv[:, None], jnp.asarray(lo)[None], jnp.asarray(hi)[None])
    ray_meets = (np.maximum(np.asarray(t_in), near[:, None]) <= np.asarray(t_out)) & active[:, None]
    want = ray_meets.reshape(npk, size, -1).any(1)
    assert want.sum() > 50
    assert np.all(got[want])
    tight = spread[:, 0, 0] == 1e-3
    assert got[tight].mean() < 3 * want[tight].mean() + 0.02


def jax_tree_expand(bounds):
    """Packet bounds broadcast against a box axis (one more axis after the packets)."""
    import jax

    return jax.tree_util.tree_map(lambda a: a[:, None], bounds)


def test_expand_masks_against_dense_pairs():
    """The host expansion of the packets' leaf masks gives exactly the (lane, piece) pairs
    of a dense boolean table, for packets of 64 rays and of 16 (a part-filled word)."""
    from tubejax._traverse import expand_masks

    rng = np.random.default_rng(3)
    leaf_piece = rng.permutation(500).astype(np.int32)
    for packet in (64, 16):
        n, words = 300, -(-packet // 32)
        met = rng.random((n, packet)) < 0.1
        bits = np.zeros((n, 32 * words), bool)
        bits[:, :packet] = met
        masks = np.packbits(bits.reshape(n, words, 32), axis=-1, bitorder="little").view(np.uint32).reshape(n, words)
        qp, qs = rng.integers(0, 40, n).astype(np.int32), rng.integers(0, 500, n).astype(np.int32)
        pad = lambda a: np.concatenate([a, np.zeros((7,) + a.shape[1:], a.dtype)])  # noqa: E731 (entries past the count)
        lane, piece = expand_masks((pad(qp), pad(qs), pad(masks)), n, packet, leaf_piece)
        pair, ray = np.nonzero(met)
        want = sorted(zip(qp[pair] * packet + ray, leaf_piece[qs[pair]]))
        assert sorted(zip(lane, piece)) == want and len(want) > 0


def test_ray_groups_fit_the_buffer():
    """Groups of consecutive rays cover every ray once, each within the capacity and
    as few as a greedy cut gives; one ray over the capacity is an error naming it."""
    from tubejax._trace import _ray_groups

    rng = np.random.default_rng(4)
    ray = rng.integers(0, 1000, 20_000)
    assert _ray_groups(ray, 1000, 20_000) == [(0, 1000)]
    groups = _ray_groups(ray, 1000, 3_000)
    counts = np.bincount(ray, minlength=1000)
    assert groups[0][0] == 0 and groups[-1][1] == 1000
    assert all(a[1] == b[0] for a, b in zip(groups, groups[1:]))
    sizes = [counts[g0:g1].sum() for g0, g1 in groups]
    assert max(sizes) <= 3_000 and sum(sizes) == ray.size
    assert all(s + counts[g1] > 3_000 for s, (_, g1) in zip(sizes[:-1], groups[:-1]))  # each cut is needed
    with pytest.raises(RuntimeError, match="single ray"):
        _ray_groups(np.zeros(50, np.int64), 4, 10)


def test_morton_codes_interleave_bits():
    """Bit b of axis k lands on bit 3 b + k (checked bit by bit at 21 and 10 bits)."""
    from tubejax._bvh import morton_codes

    rng = np.random.default_rng(5)
    for bits in (21, 10):
        p = rng.normal(size=(200, 3))
        code = morton_codes(p, bits)
        lo, hi = p.min(0), p.max(0)
        q = ((p - lo) / (hi - lo) * ((1 << bits) - 1)).astype(np.uint64)  # the quantisation
        want = np.zeros(200, np.uint64)
        for b in range(bits):
            for k in range(3):
                want |= ((q[:, k] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + k)
        assert np.array_equal(code, want)
    with pytest.raises(ValueError, match="21 bits"):
        morton_codes(np.zeros((2, 3)), 22)


def test_fence_passes_its_tree_through():
    """`fence` is the identity on a pytree, jitted, with a traced live count (its other
    branch would zero it)."""
    import jax
    import jax.numpy as jnp

    from tubejax._xla import fence

    tree = (jnp.arange(5.0) + 1, {"m": jnp.array([True, False, True])})
    got = jax.jit(fence)(tree, jnp.int32(3))
    assert np.array_equal(got[0], tree[0]) and np.array_equal(got[1]["m"], tree[1]["m"])
