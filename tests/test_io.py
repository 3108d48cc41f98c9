"""Loaders and savers: round trips and the documented errors (tubejax.io)."""

import os

import numpy as np
import pytest

from tubejax import datasets, io
from tubejax._polylines import Polylines, polylines_from_tubes


def _polylines(with_radius=True, with_value=True, seed=0):
    rng = np.random.default_rng(seed)
    pts = [rng.normal(size=(k, 3)) * 10 for k in (5, 2, 9)]
    rad = [rng.uniform(0.1, 1.0, len(p)) for p in pts] if with_radius else None
    val = [rng.normal(size=len(p)) for p in pts] if with_value else None
    return Polylines(pts, rad, val)


def _same(a: Polylines, b: Polylines, atol):
    assert len(a) == len(b)
    for x, y in zip(a.points, b.points):
        np.testing.assert_allclose(y, x, rtol=0, atol=atol)
    assert (a.radius is None) == (b.radius is None) and a.scalar_names == b.scalar_names
    for xa, xb in [(a.radius, b.radius)] + [(a.scalars[n], b.scalars[n]) for n in a.scalar_names]:
        if xa is not None:
            for x, y in zip(xa, xb):
                np.testing.assert_allclose(y, x, rtol=0, atol=atol)


@pytest.mark.parametrize("radius,value", [(True, True), (False, True), (True, False), (False, False)])
def test_csv_round_trip_exact(tmp_path, radius, value):
    pl = _polylines(radius, value)
    path = tmp_path / "lines.csv"
    io.save_polylines(path, pl)
    _same(pl, io.load_polylines(path), atol=0.0)  # repr() of float64 round-trips exactly


def test_csv_columns_any_order_comments_and_tubes(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("# a comment\nz,tube,x,y,value\n3,7,1,2,0.5\n6,7,4,5,0.25\n\n9,2,7,8,1\n0,2,0,0,2\n")
    pl = io.load_polylines(path)
    assert len(pl) == 2 and pl.radius is None
    np.testing.assert_array_equal(pl.points[0], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(pl.value[1], [1, 2])
    tubes = io.load(path, dtype=np.float64)  # Catmull-Rom through every point, coloured from value
    assert tubes.num_nodes == 4 and tubes.num_segments == 2 and tubes.color is not None
    np.testing.assert_array_equal(np.asarray(tubes.position)[:2], pl.points[0])


@pytest.mark.parametrize("ext", [".trk", ".tck"])
def test_streamlines_round_trip(tmp_path, ext):
    pl = _polylines(True, True)
    path = tmp_path / f"s{ext}"
    io.save_polylines(path, pl)
    back = io.load_polylines(path)
    if ext == ".tck":  # points only
        pl = Polylines(pl.points)
    # Both formats store float32: 10-ish coordinates round to ~1e-6.
    _same(pl, back, atol=2e-6)
    tubes = io.load(path)
    assert tubes.num_segments == sum(len(p) - 1 for p in pl.points)


def test_bezdat_round_trip_tubes(tmp_path):
    tubes = datasets.default_scene(dtype=np.float64)
    path = tmp_path / "scene.bezdat"
    io.save(path, tubes)
    back = io.load(path, dtype=np.float64)
    # Hermite <-> cubic Bezier is exact; text keeps 17 digits, so only rounding of b1 = b0 + t/3.
    assert back.num_nodes == tubes.num_nodes and back.num_segments == tubes.num_segments
    np.testing.assert_array_equal(np.asarray(back.segments), np.asarray(tubes.segments))
    for name in ("position", "radius", "color"):
        np.testing.assert_allclose(np.asarray(getattr(back, name)), np.asarray(getattr(tubes, name)), rtol=0, atol=1e-12)
    for name in ("tangent", "radius_tangent", "color_tangent"):
        np.testing.assert_allclose(np.asarray(getattr(back, name)), np.asarray(getattr(tubes, name)), rtol=0, atol=1e-12)


def test_bezdat_corner_duplicates_node(tmp_path):
    path = tmp_path / "corner.bezdat"
    # Two segments meeting at point 3 with different tangents (3(b3-b2) = (3,0,0) vs 3(b1-b0) = (0,3,0)).
    path.write_text(
        "BezDatA 1.0\n"
        + "".join(f"PT {x} {y} 0 0.1 255 0 0\n" for x, y in [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (3, 3)])
        + "BC 0 1 2 3\nBC 3 4 5 6\n"
    )
    t = io.load(path, dtype=np.float64)
    assert t.num_nodes == 4  # the corner point is stored twice
    np.testing.assert_allclose(np.asarray(t.tangent)[1], [3, 0, 0])
    np.testing.assert_allclose(np.asarray(t.tangent)[2], [0, 3, 0])
    np.testing.assert_allclose(np.asarray(t.color)[0], [1, 0, 0])


def test_npz_round_trip_and_polylines_from_tubes(tmp_path):
    tubes = datasets.default_scene(dtype=np.float64)
    path = tmp_path / "s.npz"
    io.save(path, tubes)
    pl = io.load_polylines(path)
    assert len(pl) == 3 and all(len(p) == 65 for p in pl.points)
    np.testing.assert_array_equal(np.concatenate(pl.points), np.asarray(tubes.position))
    assert len(polylines_from_tubes(tubes)) == 3


def test_writes_leave_no_temporary_files(tmp_path):
    pl = _polylines()
    for ext in (".csv", ".trk", ".tck"):
        io.save_polylines(tmp_path / f"a{ext}", pl)
    io.save(tmp_path / "a.bezdat", pl.to_tubes())
    assert sorted(os.listdir(tmp_path)) == ["a.bezdat", "a.csv", "a.tck", "a.trk"]


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    path = tmp_path / "keep.csv"
    path.write_text("old")
    with pytest.raises(RuntimeError):
        with io.atomic_write(path, "w") as fh:
            fh.write("partial")
            raise RuntimeError("disk full")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["keep.csv"]


# ---------------------------------------------------------------- documented errors


@pytest.mark.parametrize("ext", [".csv", ".trk", ".tck", ".bezdat", ".npz"])
def test_empty_file(tmp_path, ext):
    path = tmp_path / f"e{ext}"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match="empty file"):
        io.load(path)
    with pytest.raises(ValueError, match="empty file"):
        io.load_polylines(path)


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(FileNotFoundError):
        io.load_polylines(tmp_path / "nope.csv")
    path = tmp_path / "x.vtk"
    path.write_text("data")
    with pytest.raises(ValueError, match="unknown .*extension '.vtk'"):
        io.load(path)
    with pytest.raises(ValueError, match="unknown .*extension"):
        io.load_polylines(path)
    with pytest.raises(ValueError, match="unknown .*extension"):
        io.save(tmp_path / "x.vtk", datasets.helix(4))
    with pytest.raises(ValueError, match="unknown .*extension"):
        io.save_polylines(tmp_path / "x.obj", _polylines())


@pytest.mark.parametrize(
    "text,match",
    [
        ("tube,x,y,z\n", "header but no points"),
        ("# only a comment\n", "no header row"),
        ("tube,x,y\n0,1,2\n", "lacks column.*z"),
        ("tube,x,y,z,tubejax_w\n0,1,2,3,4\n0,1,2,3,4\n", "'tubejax_w' is reserved"),
        ("tube,x,y,z,fa,fa\n0,1,2,3,4,5\n", "repeated or empty column"),
        ("tube,x,y,z\n0,0,0,0\n0,1,1,1\n1,2,2,2\n", "tube 1 has 1 point"),
        ("tube,x,y,z\n0,0,0,0\n0,nan,1,1\n", "line 3: column 'x' is not finite"),
        ("tube,x,y,z,radius\n0,0,0,0,1\n0,1,1,1,inf\n", "line 3: column 'radius' is not finite"),
        ("tube,x,y,z\n0,0,0,0\n0,1,1,1\n0,2,2", "line 4: 3 field.*truncated"),
        ("tube,x,y,z\n0,0,0,0\n0,1,1,a\n", "line 3: not a number"),
        ("tube,x,y,z\n0.5,0,0,0\n0.5,1,1,1\n", "not an integer"),
        ("tube,x,y,z\n0,0,0,0\n0,1,1,1\n1,0,0,0\n1,1,1,1\n0,2,2,2\n0,3,3,3\n", "tube 0 appears in separate runs"),
        ("tube,x,y,z,radius\n0,0,0,0,1\n0,1,1,1,-1\n", "radius of polyline 0, point 1 is negative"),
    ],
)
def test_csv_errors(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        io.load_polylines(path)


@pytest.mark.parametrize("ext", [".trk", ".tck"])
def test_truncated_streamlines(tmp_path, ext):
    path = tmp_path / f"s{ext}"
    io.save_polylines(path, _polylines())
    data = path.read_bytes()
    for cut in (len(data) - 7, len(data) - 24, len(data) // 2):
        path.write_bytes(data[:cut])
        with pytest.raises(ValueError, match="truncated|unreadable"):
            io.load_polylines(path)


def test_streamline_with_one_point(tmp_path):
    import nibabel as nib
    from nibabel.streamlines import Tractogram

    path = tmp_path / "one.tck"
    nib.streamlines.save(Tractogram([np.zeros((3, 3), np.float32), np.ones((1, 3), np.float32)], affine_to_rasmm=np.eye(4)), str(path))
    with pytest.raises(ValueError, match="streamline 1 has 1 point"):
        io.load_polylines(path)


@pytest.mark.parametrize(
    "text,match",
    [
        ("PT 0 0 0 1 0 0 0\n", "expected header 'BezDatA 1.0'"),
        ("BezDatA 1.0\nPT 0 0 0 1 0 0 0\nPT 1 0 0 1 0 0 0\nPT 2 0 0 1 0 0 0\nPT 3 0 0 1 0 0 0\nBC 0 1 2 7\n", "outside 0..3 .truncated"),
        ("BezDatA 1.0\nPT 0 0 0 1 0 0 0\nPT 1 0 0\n", "line 3: PT record with 3 value.*truncated"),
        ("BezDatA 1.0\nPT 0 0 0 1 0 0 0\n", "no segments"),
        ("BezDatA 1.0\nPT 0 nan 0 1 0 0 0\nPT 1 0 0 1 0 0 0\nPT 2 0 0 1 0 0 0\nPT 3 0 0 1 0 0 0\nBC 0 1 2 3\n", "not finite"),
        ("BezDatA 1.0\nXX 1\n", "unknown record 'XX'"),
    ],
)
def test_bezdat_errors(tmp_path, text, match):
    path = tmp_path / "bad.bezdat"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        io.load(path)


def test_truncated_npz(tmp_path):
    path = tmp_path / "t.npz"
    io.save(path, datasets.helix(8))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated or damaged .npz"):
        io.load(path)


def test_polylines_validation():
    with pytest.raises(ValueError, match="empty set"):
        Polylines([])
    with pytest.raises(ValueError, match="polyline 1 has 1 point"):
        Polylines([np.zeros((2, 3)), np.zeros((1, 3))])
    with pytest.raises(ValueError, match="not finite"):
        Polylines([np.array([[0, 0, 0], [np.nan, 0, 0]])])
    with pytest.raises(ValueError, match="shape"):
        Polylines([np.zeros((4, 2))])
    with pytest.raises(ValueError, match="radius of polyline 0 has shape"):
        Polylines([np.zeros((3, 3))], [np.ones(2)])
