"""Tube model: constructors, validation errors that name the culprit, the .npz layout."""

import re

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

import tubejax
from tubejax import Tubes, load, save
from tubejax._split import bezier2_eval, hermite_eval, split


def chain(n=4, dtype=np.float32):
    p = np.stack([np.arange(n), np.sin(np.arange(n)), np.zeros(n)], 1).astype(float)
    return Tubes.from_arrays(p, np.full(n, 0.1), np.ones((n, 3)), dtype=dtype)


def test_from_polylines_shares_nodes_and_interpolates():
    lines = [np.random.default_rng(0).normal(size=(5, 3)), np.random.default_rng(1).normal(size=(3, 3))]
    t = Tubes.from_polylines(lines, radius=[np.linspace(0.1, 0.2, 5), np.full(3, 0.3)])
    assert t.num_nodes == 8 and t.num_segments == 6
    assert np.array_equal(np.asarray(t.segments), [[0, 1], [1, 2], [2, 3], [3, 4], [5, 6], [6, 7]])
    # Catmull-Rom interior tangent: half the central difference.
    np.testing.assert_allclose(np.asarray(t.tangent)[2], 0.5 * (lines[0][3] - lines[0][1]), rtol=1e-6)
    # The Hermite curve passes through the points at the segment ends.
    i, j = np.asarray(t.segments).T
    P, T = np.asarray(t.position, np.float64), np.asarray(t.tangent, np.float64)
    np.testing.assert_allclose(hermite_eval(P[i], T[i], P[j], T[j], 1.0), P[j], atol=1e-6)


def test_from_arrays_owns_its_arrays():
    # The caller's arrays may change afterwards; the tubes must not see it.
    p = np.stack([np.arange(4.0), np.zeros(4), np.zeros(4)], 1).astype(np.float32)
    r, d = np.full(4, 0.1, np.float32), np.ones((4, 3), np.float32)
    t = Tubes.from_arrays(p, r, d)
    p[:] = 7.0
    r[:] = 7.0
    d[:] = 7.0
    assert np.asarray(t.position)[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]
    assert np.all(np.asarray(t.radius) == np.float32(0.1)) and np.all(np.asarray(t.tangent) == 1.0)


@pytest.mark.parametrize(
    "mutate, pattern",
    [
        (lambda a: a["position"].__setitem__((2, 1), np.nan), r"position of node 2 is not finite"),
        (lambda a: a["tangent"].__setitem__((1, 0), np.inf), r"tangent of node 1 is not finite"),
        (lambda a: a["radius"].__setitem__(3, -0.5), r"radius of node 3 is negative"),
        (lambda a: a["segments"].__setitem__((1, 1), 9), r"segment 1 .* out of range"),
        (lambda a: a["segments"].__setitem__((2, 0), -1), r"segment 2 .* out of range"),
        (lambda a: a["segments"].__setitem__((0, 1), 0), r"segment 0 goes from node 0 to itself"),
        (lambda a: a.__setitem__("radius", a["radius"][:3]), r"radius has shape \(3,\).*mismatched"),
        (lambda a: a.__setitem__("segments", np.zeros((0, 2), int)), r"empty tube set"),
    ],
)
def test_validation_names_the_offender(mutate, pattern):
    a = dict(position=np.zeros((4, 3)), radius=np.full(4, 0.1), tangent=np.ones((4, 3)), radius_tangent=np.zeros(4), segments=np.array([[0, 1], [1, 2], [2, 3]]))
    a["position"][:, 0] = np.arange(4)
    mutate(a)
    with pytest.raises(ValueError, match=pattern):
        Tubes.from_arrays(a["position"], a["radius"], a["tangent"], a["radius_tangent"], a["segments"])


def test_empty_polyline_set_and_short_polyline():
    with pytest.raises(ValueError, match="empty"):
        Tubes.from_polylines([])
    with pytest.raises(ValueError, match="polyline 1 has 1 point"):
        Tubes.from_polylines([np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], np.zeros((1, 3))])


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 6),
    node=st.integers(0, 5),
    kind=st.sampled_from(["nan", "inf", "negative"]),
    field=st.sampled_from(["position", "radius", "tangent", "radius_tangent"]),
)
def test_property_bad_values_always_named(n, node, kind, field):
    node = node % n
    a = dict(position=np.arange(3 * n, dtype=float).reshape(n, 3), radius=np.full(n, 0.1), tangent=np.ones((n, 3)), radius_tangent=np.zeros(n))
    assume(kind != "negative" or field == "radius")  # only radii have a sign constraint
    val = {"nan": np.nan, "inf": -np.inf, "negative": -1e-3}[kind]
    a[field].reshape(n, -1)[node, 0] = val
    with pytest.raises(ValueError, match=re.escape(f"{field} of node {node}")):
        Tubes.from_arrays(a["position"], a["radius"], a["tangent"], a["radius_tangent"])


def test_save_load_round_trip_and_key_names(tmp_path):
    t = tubejax.datasets.helix(n_segments=8)
    path = tmp_path / "h.npz"
    save(path, t)
    with np.load(path) as data:
        assert set(data.files) == {"position", "radius", "tangent", "radius_tangent", "segments", "color", "color_tangent"}
    u = load(path)
    for k in ("position", "radius", "tangent", "radius_tangent", "segments", "color", "color_tangent"):
        np.testing.assert_array_equal(np.asarray(getattr(t, k)), np.asarray(getattr(u, k)))
    assert not list(tmp_path.glob(".*tmp"))  # no temporary left behind


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "missing.npz")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(ValueError, match="empty file"):
        load(tmp_path / "empty.npz")
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04garbage")
    with pytest.raises(ValueError, match="truncated or damaged .npz"):
        load(tmp_path / "junk.npz")
    np.savez(tmp_path / "partial.npz", position=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="missing key"):
        load(tmp_path / "partial.npz")
    (tmp_path / "x.unknownext").write_text("1")
    with pytest.raises(ValueError, match="unknown tube file extension"):
        load(tmp_path / "x.unknownext")
    # A bad value inside a file names the file and the node.
    t = chain()
    arrays = {k: np.array(getattr(t, k)) for k in ("position", "radius", "tangent", "radius_tangent", "segments")}
    arrays["radius"][1] = -1
    np.savez(tmp_path / "neg.npz", **arrays)
    with pytest.raises(ValueError, match=r"neg.npz: radius of node 1 is negative"):
        load(tmp_path / "neg.npz")


def test_atomic_save_keeps_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "t.npz"
    save(path, chain())
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError):
        save(path, chain(6))
    assert path.read_bytes() == before
    assert not list(tmp_path.glob(".*tmp"))


@pytest.mark.parametrize("c", [0.25, 1 / 3, 0.2667])
def test_split_joint_is_c1_and_ends_interpolate(c):
    t = tubejax.datasets.helix(n_segments=4, dtype=np.float64)
    s = split(t, c)
    ctrl = np.asarray(s.control)
    np.testing.assert_allclose(ctrl[0::2, 2], ctrl[1::2, 0])  # joint shared
    # C1 at the joint: end tangent of half 1 equals start tangent of half 2.
    np.testing.assert_allclose(ctrl[0::2, 2] - ctrl[0::2, 1], ctrl[1::2, 1] - ctrl[1::2, 0], atol=1e-12)
    np.testing.assert_allclose(ctrl[0::2, 0], np.asarray(t.position)[:-1])
    np.testing.assert_allclose(ctrl[1::2, 2], np.asarray(t.position)[1:])


def test_default_split_keeps_end_tangents_and_midpoint():
    t = tubejax.datasets.helix(n_segments=3, dtype=np.float64)
    s = split(t)  # default c = 0.25
    P, T = np.asarray(t.position), np.asarray(t.tangent)
    ctrl = np.asarray(s.control)
    i, j = P[:-1], P[1:]
    # d/dt of the first half at t=0 in the segment's parameter (t_local = 2 t) equals the cubic's.
    np.testing.assert_allclose(2 * 2 * (ctrl[0::2, 1] - ctrl[0::2, 0]), T[:-1], atol=1e-12)
    np.testing.assert_allclose(ctrl[0::2, 2], hermite_eval(i, T[:-1], j, T[1:], 0.5), atol=1e-12)
    np.testing.assert_allclose(bezier2_eval(ctrl[1], 1.0), P[1])
