"""Nearest hit over a tube set: against all pairs, chunking, bad rays, the command line."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tubejax import Tubes, datasets, intersect, orbit_camera, save, split, trace


def all_pairs(o, d, tubes):
    s = split(tubes)
    f = jax.jit(jax.vmap(jax.vmap(intersect, in_axes=(None, None, 0, 0)), in_axes=(0, 0, None, None)))
    h = f(jnp.asarray(o), jnp.asarray(d), s.control, s.control_radius)
    dist = np.where(h.hit, h.distance, np.inf)
    k = dist.argmin(1)
    t = 0.5 * (np.asarray(s.half)[k] + np.asarray(h.t)[np.arange(len(k)), k])
    return dist.min(1), np.asarray(s.segment)[k], t


@pytest.fixture(scope="module")
def scene():
    tubes = datasets.default_scene()
    cam = orbit_camera(tubes, width=40, height=40)
    o, d = cam.rays()
    return tubes, o, d, trace(o, d, tubes, method="bisection")  # all_pairs is the split's


# The brute force in small chunks compiles a program of its own (18 s): slow set; the
# default brute force is checked against the BVH in tests/test_bvh.py.
@pytest.mark.parametrize("chunks", [None, pytest.param(dict(ray_chunk=300, seg_chunk=64, capacity=256, accel="none"), marks=pytest.mark.slow)])
def test_matches_all_pairs_minimum(scene, chunks):
    tubes, o, d, res = scene  # through the BVH (the default)
    if chunks is not None:  # brute force, small chunks: several candidate batches per chunk
        res = trace(o, d, tubes, method="bisection", **chunks)
    best, seg, t = all_pairs(o, d, tubes)
    assert 0.15 < res.hit.mean() < 0.8
    assert np.array_equal(res.hit, np.isfinite(best))
    np.testing.assert_allclose(res.distance[res.hit], best[res.hit], rtol=1e-5)
    # Same segment and parameter except at joints, where two sub-segments tie.
    same = res.segment == np.where(res.hit, seg, -1)
    assert same.mean() > 0.99
    # float32 rounding differs between batch shapes, so one bisection step may go the other
    # way: within one final bracket, 2^-10 of the sub-segment = 2^-11 of the segment.
    np.testing.assert_allclose(res.t[same & res.hit], t[same & res.hit], atol=2.0**-11)
    assert np.all((res.t >= 0) & (res.t <= 1))


def test_float64_tubes_trace_in_float64():
    t64 = datasets.helix(n_segments=8, dtype=np.float64)
    o = np.array([[3.0, 0.0, 0.0]])
    res = trace(o, -o, t64, seg_chunk=16)  # direction not unit: distances along the unit one
    assert res.distance.dtype == np.float64 and res.hit[0]
    np.testing.assert_allclose(res.distance[0], 1.95, rtol=1e-9)


def test_bad_rays_are_named():
    tubes = datasets.helix(n_segments=4)
    o = np.zeros((3, 3))
    d = np.ones((3, 3))
    d[2] = np.nan
    with pytest.raises(ValueError, match="direction of ray 2 is not finite"):
        trace(o, d, tubes)
    d[2] = 0.0
    with pytest.raises(ValueError, match="direction of ray 2 is zero"):
        trace(o, d, tubes)
    with pytest.raises(ValueError, match=r"shape \(R, 3\)"):
        trace(o[:, :2], d[:, :2], tubes)
    with pytest.raises(ValueError, match="iterations"):
        trace(o, np.ones((3, 3)), tubes, iterations=0)


def test_origin_inside_a_chain_leaves_the_union():
    # A straight tube of 4 segments along x; the ray starts inside near a joint.
    p = np.stack([np.arange(5.0), np.zeros(5), np.zeros(5)], 1)
    tubes = Tubes.from_arrays(p, 0.5, np.tile([1.0, 0, 0], (5, 1)), dtype=np.float32)
    res = trace(np.array([[1.1, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]), tubes)
    np.testing.assert_allclose(res.distance[0], 4.5 - 1.1, rtol=1e-5)  # the far end cap
    res = trace(np.array([[1.05, 0.1, 0.0]]), np.array([[0.0, 0.0, 1.0]]), tubes)
    np.testing.assert_allclose(res.distance[0], np.sqrt(0.25 - 0.01), rtol=1e-5)


def run_cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "tubejax", *args], capture_output=True, text=True, timeout=600, **kw)


def test_cli_trace_round_trip(tmp_path, scene):
    tubes, o, d, full = scene
    save(tmp_path / "T.npz", tubes)
    np.savez(tmp_path / "R.npz", origin=o[:200], direction=d[:200])
    p = run_cli("trace", "--tubes", str(tmp_path / "T.npz"), "--rays", str(tmp_path / "R.npz"), "--out", str(tmp_path / "H.npz"), "--method", "bisection")
    assert p.returncode == 0, p.stderr
    with np.load(tmp_path / "H.npz") as h:
        assert set(h.files) == {"hit", "distance", "segment", "t", "normal"}
        hit = full.hit[:200]
        np.testing.assert_array_equal(h["hit"], hit)
        np.testing.assert_allclose(h["distance"][hit], full.distance[:200][hit], rtol=1e-5)
        np.testing.assert_array_equal(h["segment"], full.segment[:200])


def test_cli_errors_are_one_line(tmp_path):
    np.savez(tmp_path / "R.npz", origin=np.zeros((2, 3)))
    datasets_path = tmp_path / "T.npz"
    save(datasets_path, datasets.helix(n_segments=4))
    p = run_cli("trace", "--tubes", str(datasets_path), "--rays", str(tmp_path / "R.npz"), "--out", str(tmp_path / "H.npz"))
    assert p.returncode == 1
    assert "missing key(s) direction" in p.stderr and "Traceback" not in p.stderr
    p = run_cli("trace", "--tubes", str(tmp_path / "nope.npz"), "--rays", str(tmp_path / "R.npz"), "--out", str(tmp_path / "H.npz"))
    assert p.returncode == 2 and "no such tube file" in p.stderr and "Traceback" not in p.stderr
