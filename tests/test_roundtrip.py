"""Data back where it came from: per-point scalars, headers and meshes through load, fit and save.

Every file tubejax writes is read back by an independent reader: nibabel (and DIPY where
installed) for `.trk` / `.tck`, numpy for binary PLY and OBJ, `xml.etree` + base64 for VTP,
VTK's own readers where installed. Geometry and scalars are checked against the input by
dense float64 sampling of the Hermite curves written here (`_dense`), not by the fitter's
projection; mesh vertices and points on the triangles against the swept-sphere distance
`tubejax.reference.tube_distance` (min over t of |x - p(t)| - r(t), refined).
"""

import base64
import dataclasses
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from tubejax import Tubes, cli, datasets, flows, io
from tubejax._header import Header
from tubejax._model import RESERVED_NAMES
from tubejax._polylines import Polylines, chains, resample
from tubejax.fit import fit_file
from tubejax.mesh import tessellate
from tubejax.reference import Segments, hermite, tube_distance

nib = pytest.importorskip("nibabel")
from nibabel.streamlines import Field, Tractogram, TrkFile  # noqa: E402

TOL = 0.25  # mm, the fit's tolerance
SAMPLES = 1500  # per segment, for the dense checks
#: A non-identity voxel -> RAS+ mm affine (1.25 x 1.25 x 1.5 mm voxels, LAS, a small shear).
AFFINE = np.array([[-1.25, 0.0, 0.1, 90.0], [0.0, 1.25, 0.0, -126.0], [0.0, 0.0, 1.5, -72.0], [0.0, 0.0, 0.0, 1.0]])
DIMS, VOXEL_SIZES, ORDER = (145, 174, 145), (1.25, 1.25, 1.5), "LAS"
SCALARS = ("cluster", "dir[0]", "dir[1]", "dir[2]", "fa", "md")  # as tubejax's .trk gives them back (sorted fields)
INPUT_SCALARS = ("dir[0]", "dir[1]", "dir[2]", "fa", "md", "cluster")  # the input's: per-point fields, then properties


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """An input `.trk` written by nibabel (fa, md, a 3-column dir per point, a per-streamline
    cluster id; the affine above), and tubejax's fit of it to `.trk`, `.npz` and `.tck`."""
    root = tmp_path_factory.mktemp("roundtrip")
    pl = flows.tractography(seed=3).subset(range(24))
    rng = np.random.default_rng(0)
    fa = [v.astype(np.float32)[:, None] for v in pl.value]
    md = [(1e-3 * (1 + 0.2 * np.sin(0.05 * np.arange(len(p)))))[:, None].astype(np.float32) for p in pl.points]
    direction = [np.abs(np.gradient(p, axis=0) / np.linalg.norm(np.gradient(p, axis=0), axis=1, keepdims=True)).astype(np.float32) for p in pl.points]
    cluster = [np.array([k % 3], np.float32) for k in range(len(pl))]
    header = {Field.VOXEL_TO_RASMM: AFFINE, Field.DIMENSIONS: np.array(DIMS), Field.VOXEL_SIZES: np.array(VOXEL_SIZES), Field.VOXEL_ORDER: ORDER.encode()}
    tract = Tractogram([p.astype(np.float32) for p in pl.points], data_per_point={"fa": fa, "md": md, "dir": direction}, data_per_streamline={"cluster": cluster}, affine_to_rasmm=np.eye(4))
    source = root / "in.trk"
    TrkFile(tract, header=header).save(str(source))
    assert rng is not None
    out = {}
    for ext in (".trk", ".npz", ".tck"):
        out[ext] = root / f"fit{ext}"
        out[f"totals{ext}"] = fit_file(source, out[ext], TOL, progress=False)
    return dict(root=root, source=source, **out)


def _dense(tubes: Tubes, chain, samples=SAMPLES):
    """Position, radius and values of one chain at `samples` parameters per segment (float64)."""
    seg = np.asarray(tubes.segments)[chain]
    t = np.broadcast_to(np.linspace(0.0, 1.0, samples + 1), (len(seg), samples + 1))
    i, j = seg[:, 0], seg[:, 1]
    field = lambda v, d: hermite(np.asarray(v, np.float64)[i], np.asarray(d, np.float64)[i], np.asarray(v, np.float64)[j], np.asarray(d, np.float64)[j], t)  # noqa: E731
    pos = field(tubes.position, tubes.tangent).reshape(-1, 3)
    rad = field(tubes.radius, tubes.radius_tangent).reshape(-1)
    val = None if tubes.values is None else field(tubes.values, tubes.value_tangent).reshape(len(pos), -1)
    return pos, rad, val


def _off_curve(tubes, chain, points):
    """Largest distance of `points` from the chain's centre curve: nearest dense sample, less
    half the largest gap between samples (a lower bound of nothing, an upper bound slack)."""
    pos, _, _ = _dense(tubes, chain, 4000)
    gap = np.linalg.norm(np.diff(pos, axis=0), axis=1).max()
    return float(np.sqrt(((points[:, None] - pos[None]) ** 2).sum(-1).min(axis=1)).max() - 0.5 * gap)


def _input(work):
    return io.load_polylines(work["source"])


# ---------------------------------------------------------------- .trk -> fit -> .trk


def test_trk_keeps_affine_header_and_every_scalar(work):
    src, out = nib.streamlines.load(str(work["source"])), nib.streamlines.load(str(work[".trk"]))
    for key in (Field.VOXEL_TO_RASMM, Field.DIMENSIONS, Field.VOXEL_SIZES):
        np.testing.assert_array_equal(out.header[key], src.header[key])
    assert out.header[Field.VOXEL_ORDER] == src.header[Field.VOXEL_ORDER] == ORDER.encode()
    np.testing.assert_allclose(out.header[Field.VOXEL_TO_RASMM], AFFINE, rtol=0, atol=1e-6)
    assert set(out.tractogram.data_per_point) == {"fa", "md", "dir", "cluster", "radius", io.HERMITE_FIELD}
    assert out.tractogram.data_per_point["dir"][0].shape[1] == 3  # regrouped into one 3-column field
    assert len(out.streamlines) == len(src.streamlines)
    # the input's scalars, in order, as tubejax loads the input
    assert _input(work).scalar_names == INPUT_SCALARS
    dipy_utils = pytest.importorskip("dipy.io.utils")
    assert dipy_utils.is_header_compatible(str(work["source"]), str(work[".trk"]))


def test_fitted_geometry_and_scalars_match_the_input(work):
    """Every input point within the tolerance of its tube (dense check); every scalar's
    spline within the reported error at the point's nearest curve point, and far better
    than the scalar's own spread."""
    pl = _input(work)
    tubes = io.load(work[".trk"], dtype=np.float64)
    reported = work["totals.trk"].value_max_error
    assert tubes.value_names == SCALARS and set(reported) == set(SCALARS)
    table = [t[:, [INPUT_SCALARS.index(n) for n in SCALARS]] for t in pl.scalar_table()]  # in the output's order
    worst = np.zeros(len(SCALARS))
    residual = []
    for k, chain in enumerate(chains(tubes)):
        pos, rad, val = _dense(tubes, chain)
        gap = np.linalg.norm(np.diff(pos, axis=0), axis=1).max()
        d2 = ((pl.points[k][:, None, :] - pos[None]) ** 2).sum(-1)
        j = d2.argmin(axis=1)
        assert np.sqrt(d2[np.arange(len(j)), j]).max() <= TOL + gap, k
        vgap = np.abs(np.diff(val, axis=0)).max(axis=0)
        worst = np.maximum(worst, np.abs(val[j] - table[k]).max(axis=0) - vgap)
        residual.append(val[j] - table[k])
    rms = np.sqrt((np.concatenate(residual) ** 2).mean(axis=0))
    spread = np.concatenate(table).std(axis=0)
    for n, name in enumerate(SCALARS):
        assert worst[n] <= reported[name] * (1 + 1e-3) + 1e-6, (name, worst[n], reported[name])
        assert rms[n] <= 0.3 * spread[n] + 1e-6, (name, rms[n], spread[n])  # the spline explains >= 91% of the variance
    assert reported["cluster"] < 1e-4  # constant along each streamline: fitted exactly


def test_trk_points_lie_on_the_tubes_at_the_input_spacing(work):
    """The written polyline: every node a point, steps at most the input's mean spacing,
    every point on the fitted curve (float32)."""
    pl = _input(work)
    step = pl.arc_length() / (pl.num_points - len(pl))
    tubes = io.load(work[".npz"], dtype=np.float64)
    written = nib.streamlines.load(str(work[".trk"])).streamlines
    for k, chain in enumerate(chains(tubes)):
        pts = np.asarray(written[k], np.float64)
        steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        assert steps.max() <= step * 1.02  # equal arc length within a segment: chords a little shorter
        nodes = np.asarray(tubes.position)[np.r_[np.asarray(tubes.segments)[chain, 0], np.asarray(tubes.segments)[chain[-1], 1]]]
        assert np.abs(pts[:, None] - nodes[None]).sum(-1).min(axis=0).max() < 1e-3  # every node is a point
        assert _off_curve(tubes, chain, pts) < 1e-4


def test_trk_restores_the_exact_tubes(work):
    a, b = io.load(work[".npz"]), io.load(work[".trk"])
    assert a.header == b.header
    assert a.value_names == INPUT_SCALARS and b.value_names == SCALARS  # a .trk's fields come back sorted by name
    order = [b.value_names.index(n) for n in a.value_names]
    b = dataclasses.replace(b, values=b.values[:, order], value_tangent=b.value_tangent[:, order], value_names=a.value_names)
    np.testing.assert_array_equal(np.asarray(a.segments), np.asarray(b.segments))
    scale = float(np.abs(np.asarray(a.position)).max())
    np.testing.assert_allclose(np.asarray(b.position), np.asarray(a.position), rtol=0, atol=4 * np.finfo(np.float32).eps * scale)  # through the affine
    for name in ("tangent", "radius", "radius_tangent", "values", "value_tangent", "color", "color_tangent"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(np.asarray(y), np.asarray(x), err_msg=name)


def test_trk_edited_elsewhere_is_read_from_its_points(work, tmp_path):
    """Streamlines rotated by another tool (per-point data untouched) no longer match the
    stored tangents: a warning, and Catmull-Rom through the points with every scalar."""
    obj = nib.streamlines.load(str(work[".trk"]))
    moved = obj.tractogram.copy()
    xyz = moved.streamlines._data
    xyz[:] = np.stack([-xyz[:, 1], xyz[:, 0], xyz[:, 2]], axis=1)  # 90 degrees about z
    path = tmp_path / "moved.trk"
    TrkFile(moved, header=obj.header).save(str(path))
    with pytest.warns(UserWarning, match="do not match the streamlines"):
        tubes = io.load(path)
    assert tubes.num_nodes == sum(len(s) for s in moved.streamlines)
    assert tubes.value_names == SCALARS


# ---------------------------------------------------------------- .tck and .npz


def test_tck_gets_the_resampled_curve(work):
    tubes = io.load(work[".npz"], dtype=np.float64)
    tck = nib.streamlines.load(str(work[".tck"]))
    assert len(tck.streamlines) == len(chains(tubes))
    for k, chain in enumerate(chains(tubes)):
        assert _off_curve(tubes, chain, np.asarray(tck.streamlines[k], np.float64)) < 1e-4
    back = io.load(work[".tck"])  # Catmull-Rom through the written points; a .tck has no affine
    assert back.num_nodes == sum(len(s) for s in tck.streamlines) and back.header.matrix.tolist() == np.eye(4).tolist()


def test_npz_keeps_values_and_header(work, tmp_path):
    raw = np.load(work[".npz"])
    np.testing.assert_array_equal(raw["affine"], np.asarray(nib.streamlines.load(str(work["source"])).header[Field.VOXEL_TO_RASMM], np.float64))
    assert raw["voxel_order"] == ORDER and tuple(raw["dimensions"]) == DIMS and tuple(raw["value_names"]) == INPUT_SCALARS
    tubes = io.load(work[".npz"])
    assert tubes.header.voxel_sizes == VOXEL_SIZES and tubes.values.shape == (tubes.num_nodes, len(INPUT_SCALARS))
    io.save(tmp_path / "again.npz", tubes)
    again = io.load(tmp_path / "again.npz")
    assert again.header == tubes.header and again.value_names == tubes.value_names
    np.testing.assert_array_equal(np.asarray(again.values), np.asarray(tubes.values))
    np.testing.assert_array_equal(tubes.value("fa"), np.asarray(tubes.values)[:, INPUT_SCALARS.index("fa")])


def test_csv_and_npz_polylines_keep_named_scalars(tmp_path):
    rng = np.random.default_rng(1)
    pts = [rng.normal(size=(k, 3)) for k in (4, 7)]
    pl = Polylines(pts, scalars={"FA": [rng.random(len(p)) for p in pts], "speed": [rng.random(len(p)) for p in pts]})
    io.save_polylines(tmp_path / "p.csv", pl)
    back = io.load_polylines(tmp_path / "p.csv")
    assert back.scalar_names == ("FA", "speed")
    for name in back.scalar_names:
        for x, y in zip(pl.scalars[name], back.scalars[name]):
            np.testing.assert_array_equal(x, y)
    tubes = io.load(tmp_path / "p.csv", dtype=np.float64)  # Catmull-Rom: interpolates every point's scalars
    np.testing.assert_array_equal(tubes.value("speed"), np.concatenate(pl.scalars["speed"]))
    io.save(tmp_path / "t.npz", tubes)
    again = io.load_polylines(tmp_path / "t.npz")  # a tube file's node chains, scalars by name
    assert again.scalar_names == ("FA", "speed")
    np.testing.assert_array_equal(np.concatenate(again.scalars["FA"]), np.concatenate(pl.scalars["FA"]))


def test_tubes_pytree_without_and_with_values():
    """Optional fields are None (no leaves); values are leaves, names and header static."""
    import jax

    from tubejax import split

    h = datasets.helix(6)
    plain = Tubes.from_arrays(h.position, h.radius, h.tangent, h.radius_tangent, h.segments)
    assert len(jax.tree_util.tree_leaves(plain)) == 5 and plain.values is None and plain.header is None
    t = Tubes.from_polylines([np.random.default_rng(2).normal(size=(6, 3))], 0.1, values=[np.arange(6.0)], value_names=("fa",), header=Header(affine=AFFINE))
    assert len(jax.tree_util.tree_leaves(t)) == 7
    s = jax.jit(split)(t)
    np.testing.assert_allclose(np.asarray(s.control_values[0, 0]), [0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.control_values[-1, -1]), [5.0], atol=1e-5)
    total = jax.jit(lambda tb: tb.values.sum() + tb.position.sum())(t)
    assert np.isfinite(float(total))


# ---------------------------------------------------------------- meshes


@pytest.fixture(scope="module")
def mesh_files(tmp_path_factory):
    """A coloured helix with varying radius and two scalars, and a short second chain, as
    PLY, OBJ and VTP (one tessellation)."""
    root = tmp_path_factory.mktemp("mesh")
    s = np.linspace(0, 3 * np.pi, 13)
    helix = np.stack([np.cos(s), np.sin(s), 0.25 * s], axis=1)
    line = np.array([[2.5, 0, 0], [3.0, 0.4, 0.2], [3.4, 1.0, 0.3]])
    radius = [0.15 + 0.05 * np.sin(s), np.array([0.1, 0.15, 0.12])]
    values = [np.stack([np.cos(s), s], axis=1), np.array([[0.0, 1.0], [0.5, 2.0], [1.0, 3.0]])]
    colors = [np.stack([0.5 + 0.5 * np.cos(s), np.full(len(s), 0.5), 0.5 - 0.5 * np.cos(s)], axis=1), np.full((3, 3), 0.25)]
    tubes = Tubes.from_polylines([helix, line], radius, colors, values=values, value_names=("wave", "mean diffusivity"), dtype=np.float64)
    eps = 0.005
    mesh = tessellate(tubes, eps)
    for ext in (".ply", ".obj", ".vtp"):
        io.save(root / f"m{ext}", tubes, chord_error=eps)
    return dict(root=root, tubes=tubes, mesh=mesh, eps=eps)


def _read_ply(path):
    """Vertices (structured array) and faces `(F, 3)` of a binary little-endian PLY (numpy)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    assert lines[:2] == ["ply", "format binary_little_endian 1.0"]
    kinds = {"float": "<f4", "uchar": "u1", "int": "<i4"}
    elements, current = {}, None
    for ln in lines:
        f = ln.split()
        if f[0] == "element":
            current = f[1]
            elements[current] = [int(f[2]), []]
        elif f[0] == "property" and f[1] != "list":
            elements[current][1].append((f[2], kinds[f[1]]))
    n_vert, vfields = elements["vertex"]
    vert = np.frombuffer(data, dtype=vfields, count=n_vert, offset=end)
    n_face = elements["face"][0]
    face = np.frombuffer(data, dtype=[("n", "u1"), ("v", "<i4", (3,))], count=n_face, offset=end + vert.nbytes)
    assert np.all(face["n"] == 3) and end + vert.nbytes + face.nbytes == len(data)
    return vert, face["v"].astype(np.int64)


def _read_vtp(path):
    """Arrays of a VTK XML PolyData file with inline base64 data (UInt64 headers)."""
    types = {"Float32": "<f4", "UInt8": "u1", "Int32": "<i4", "Int64": "<i8"}
    root = ET.parse(path).getroot()
    assert root.get("type") == "PolyData" and root.get("header_type") == "UInt64"
    piece = root.find("PolyData/Piece")
    out = {}
    for section in ("PointData", "Points", "Polys"):
        for arr in piece.find(section).findall("DataArray"):
            raw = base64.b64decode(arr.text.strip())
            size = int(np.frombuffer(raw[:8], "<u8")[0])
            a = np.frombuffer(raw[8 : 8 + size], types[arr.get("type")])
            out[arr.get("Name") or section] = a.reshape(-1, int(arr.get("NumberOfComponents", "1")))
    return int(piece.get("NumberOfPoints")), int(piece.get("NumberOfPolys")), out


def _closed_and_outward(vertices, normals, faces):
    undirected = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, count = np.unique(undirected, axis=0, return_counts=True)
    assert np.all(count == 2), "an edge not shared by exactly two triangles"
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed), "inconsistent winding"
    cross = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    big = np.linalg.norm(cross, axis=1) > 1e-10
    assert np.all((cross * normals[faces].sum(axis=1)).sum(axis=1)[big] > 0), "a triangle wound inward"


def test_ply_read_back(mesh_files):
    mesh = mesh_files["mesh"]
    vert, faces = _read_ply(mesh_files["root"] / "m.ply")
    assert len(vert) == len(mesh.vertices) and len(faces) == len(mesh.faces)
    xyz = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    nrm = np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1).astype(np.float64)
    np.testing.assert_allclose(xyz, mesh.vertices, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
    assert set(vert.dtype.names) >= {"red", "green", "blue", "wave", "mean_diffusivity", "tube"}
    assert set(np.unique(vert["tube"])) == {0, 1}
    _closed_and_outward(xyz, nrm, faces)
    # Euler characteristic 2 per closed chain (each a sphere's topology)
    edges = len(np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1), axis=0))
    assert len(xyz) - edges + len(faces) == 2 * 2


def test_mesh_within_the_chord_error(mesh_files):
    """Vertices on the surface; points inside triangles (edge midpoints, centroids, random)
    within the chord error of the swept-sphere surface (distance to the spheres, refined)."""
    mesh, tubes, eps = mesh_files["mesh"], mesh_files["tubes"], mesh_files["eps"]
    rng = np.random.default_rng(5)
    faces = mesh.faces[rng.choice(len(mesh.faces), 1200, replace=False)]
    w = rng.dirichlet([1, 1, 1], len(faces))
    w[:200], w[200:400], w[400:600] = [0.5, 0.5, 0], [0, 0.5, 0.5], [1 / 3, 1 / 3, 1 / 3]
    points = np.einsum("fk,fkd->fd", w, mesh.vertices[faces])
    vertices = mesh.vertices[rng.choice(len(mesh.vertices), 400, replace=False)]
    for pts, tube, bound in ((points, mesh.tube[faces[:, 0]], eps), (vertices, None, 1e-9)):
        tube = mesh.tube[np.abs(mesh.vertices[:, None] - pts[None]).sum(-1).argmin(0)] if tube is None else tube
        best = np.full(len(pts), np.inf)
        for c, chain in enumerate(chains(tubes)):
            sel = np.flatnonzero(tube == c)
            for s in chain:
                best[sel] = np.minimum(best[sel], tube_distance(pts[sel], Segments.from_tubes(tubes, np.full(len(sel), s)), samples=257))
        assert np.abs(best).max() <= bound, (np.abs(best).max(), bound)


def test_mesh_colours_and_values_follow_the_splines(mesh_files):
    """A vertex's values and colour are the splines' at its ring, i.e. (the radius varies
    slowly) at the centre-curve point nearest to the vertex; caps take the end values."""
    mesh, tubes = mesh_files["mesh"], mesh_files["tubes"]
    rgb = (np.asarray(tubes.color), np.asarray(tubes.color_tangent))
    for c, chain in enumerate(chains(tubes)):
        pos, _, val = _dense(tubes, chain, 400)
        seg = np.asarray(tubes.segments)[chain]
        t = np.broadcast_to(np.linspace(0.0, 1.0, 401), (len(seg), 401))
        col = hermite(rgb[0][seg[:, 0]], rgb[1][seg[:, 0]], rgb[0][seg[:, 1]], rgb[1][seg[:, 1]], t).reshape(-1, 3)
        mine = np.flatnonzero(mesh.tube == c)
        j = ((mesh.vertices[mine][:, None] - pos[None]) ** 2).sum(-1).argmin(axis=1)
        span = np.ptp(val, axis=0)
        assert np.all(np.abs(mesh.values[mine] - val[j]) <= 0.02 * span + 1e-9), c
        assert np.all(np.abs(mesh.colors[mine] - np.clip(col[j], 0, 1)) <= 0.02), c


def test_obj_and_vtp_read_back(mesh_files):
    mesh = mesh_files["mesh"]
    lines = (mesh_files["root"] / "m.obj").read_text().splitlines()
    v = np.array([ln.split()[1:] for ln in lines if ln.startswith("v ")], np.float64)
    vn = np.array([ln.split()[1:] for ln in lines if ln.startswith("vn ")], np.float64)
    f = np.array([[int(x.split("//")[0]) for x in ln.split()[1:]] for ln in lines if ln.startswith("f ")]) - 1
    assert v.shape == (len(mesh.vertices), 6) and len(vn) == len(mesh.vertices) and len(f) == len(mesh.faces)
    np.testing.assert_allclose(v[:, :3], mesh.vertices, rtol=0, atol=1e-6)
    _closed_and_outward(v[:, :3], vn, f)
    n_points, n_polys, arrays = _read_vtp(mesh_files["root"] / "m.vtp")
    assert n_points == len(mesh.vertices) and n_polys == len(mesh.faces)
    np.testing.assert_allclose(arrays["Points"], mesh.vertices, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(arrays["connectivity"].reshape(-1, 3), mesh.faces)
    np.testing.assert_array_equal(arrays["offsets"][:, 0], 3 * np.arange(1, n_polys + 1))
    assert set(arrays) >= {"Normals", "Colors", "wave", "mean diffusivity", "tube"}
    np.testing.assert_allclose(arrays["mean diffusivity"][:, 0], mesh.values[:, 1], rtol=1e-6)


def test_vtk_reads_the_meshes(mesh_files):
    vtk = pytest.importorskip("vtk")
    mesh = mesh_files["mesh"]
    for ext, reader in ((".ply", vtk.vtkPLYReader), (".obj", vtk.vtkOBJReader), (".vtp", vtk.vtkXMLPolyDataReader)):
        r = reader()
        r.SetFileName(str(mesh_files["root"] / f"m{ext}"))
        r.Update()
        out = r.GetOutput()
        assert out.GetNumberOfCells() == len(mesh.faces), ext
        if ext != ".obj":  # OBJ readers split vertices by normal index
            assert out.GetNumberOfPoints() == len(mesh.vertices), ext
    feature = vtk.vtkFeatureEdges()  # a closed surface has no boundary or non-manifold edges
    feature.SetInputConnection(r.GetOutputPort())
    feature.BoundaryEdgesOn()
    feature.NonManifoldEdgesOn()
    feature.FeatureEdgesOff()
    feature.ManifoldEdgesOff()
    feature.Update()
    assert feature.GetOutput().GetNumberOfCells() == 0


def test_fit_to_mesh_from_the_command_line(work, tmp_path, capsys):
    out = tmp_path / "fit.ply"
    assert cli.main(["fit", str(work["source"]), "--tol", str(TOL), "--out", str(out), "--chord-error", "0.05", "--no-cache", "--progress", "off"]) == 0
    vert, faces = _read_ply(out)
    assert len(vert) > 0 and "fa" in vert.dtype.names
    assert cli.main(["export", str(work[".trk"]), "--out", str(tmp_path / "e.vtp"), "--chord-error", "0.05"]) == 0
    assert "triangles" in capsys.readouterr().out


# ---------------------------------------------------------------- bad input


def test_bad_scalars_and_names():
    pts = [np.zeros((3, 3)) + np.arange(3)[:, None]]
    with pytest.raises(ValueError, match="fa of polyline 0 has shape .*mismatched lengths"):
        Polylines(pts, scalars={"fa": [np.zeros(4)]})
    for name in RESERVED_NAMES + ("tubejax_hermite",):
        with pytest.raises(ValueError, match="is reserved"):
            Polylines(pts, scalars={name: [np.zeros(3)]})
    with pytest.raises(ValueError, match="value 'fa' has 2 entries, expected one per node"):
        Tubes.from_arrays(pts[0], 0.1, np.zeros((3, 3)), values={"fa": [1.0, 2.0]})
    with pytest.raises(ValueError, match="values 'md' of node 1 is not finite"):
        Tubes.from_arrays(pts[0], 0.1, np.zeros((3, 3)), values={"fa": [1.0, 2.0, 3.0], "md": [0, np.nan, 0]})
    with pytest.raises(ValueError, match="value name 'fa' given more than once"):
        Tubes.from_arrays(pts[0], 0.1, np.zeros((3, 3)), values=np.zeros((3, 2)), value_names=("fa", "fa"))
    with pytest.raises(ValueError, match="voxel order"):
        Header(voxel_order="RAR")


def test_bad_outputs(tmp_path, capsys):
    tubes = datasets.helix(5)
    with pytest.raises(ValueError, match="unknown tube file extension '.stl'"):
        io.save(tmp_path / "x.stl", tubes)
    with pytest.raises(ValueError, match="option.* step do not apply to .ply"):
        io.save(tmp_path / "x.ply", tubes, step=0.1)
    many = Tubes.from_arrays(tubes.position, tubes.radius, tubes.tangent, values={f"s{k}": np.zeros(tubes.num_nodes) for k in range(9)})
    with pytest.raises(ValueError, match="at most 10 named per-point fields"):
        io.save(tmp_path / "x.trk", many)
    long = Tubes.from_arrays(tubes.position, tubes.radius, tubes.tangent, values={"a_name_far_too_long_for_trackvis": np.zeros(tubes.num_nodes)})
    with pytest.raises(ValueError, match="too long for a .trk"):
        io.save(tmp_path / "x.trk", long)
    assert not list(tmp_path.iterdir())  # nothing left behind
    src = tmp_path / "h.npz"
    io.save(src, tubes)
    for argv, match in (
        (["export", str(src), "--out", str(tmp_path / "x.stl")], "extension must be one of"),
        (["export", str(src), "--out", str(tmp_path / "x.ply"), "--step", "0.1"], "--step: applies to .trk, .tck output"),
        (["export", str(src), "--out", str(tmp_path / "x.trk"), "--step", "0.1", "--chord-error", "0.1"], "give one of them"),
    ):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.npz"]


def test_resample_bad_step():
    with pytest.raises(ValueError, match="step must be a positive number"):
        resample(datasets.helix(4), step=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pl, where = resample(datasets.helix(4), chord_error=1e-3)
    assert len(pl) == 1 and where[0][0, 1] == 0.0 and where[0][-1, 1] == 1.0


def test_concatenation_keeps_values_header_and_errors():
    """Chunks of a fit join with their scalars, header and per-scalar errors (the largest)."""
    from tubejax import fit as F
    from tubejax._model import concatenate
    from tubejax.fit._reduce import concatenate as join_reductions

    pl = flows.tractography(seed=4).subset(range(8))
    pl = Polylines(pl.points, pl.radius, pl.value, scalars={"md": [np.linspace(0, 1, len(p)) for p in pl.points]}, header=Header(affine=AFFINE))
    parts = [F.fit(pl.subset(range(0, 4)), TOL), F.fit(pl.subset(range(4, 8)), TOL)]
    joined = join_reductions(parts, method="fit", seconds=0.0)
    assert joined.tubes.value_names == ("value", "md") and joined.tubes.header == Header(affine=AFFINE)
    assert joined.tubes.num_nodes == sum(p.tubes.num_nodes for p in parts)
    for name in ("value", "md"):
        assert joined.info["value_max_error"][name] == max(p.info["value_max_error"][name] for p in parts)
    np.testing.assert_array_equal(np.asarray(joined.tubes.values), np.concatenate([np.asarray(p.tubes.values) for p in parts]))
    other = Tubes.from_arrays(np.zeros((2, 3)), 0.1, np.ones((2, 3)), values={"fa": [0.0, 1.0]})
    with pytest.raises(ValueError, match="has values \\['fa'\\], the first has \\['value', 'md'\\]"):
        concatenate([joined.tubes, other])
