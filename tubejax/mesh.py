"""Triangle meshes of the tube surface, for tools that take meshes (ParaView, Blender, MeshLab).

`tessellate(tubes, chord_error)` builds the swept-sphere surface the ray caster shows, as a
closed triangle mesh per chain of segments (`tubejax._polylines.chains`):

1. **Rings.** The envelope of the spheres B(p(t), r(t)) touches each sphere in its
   characteristic circle: the points p + r (cos(phi) e - sin(phi) T) for unit e normal to
   the unit tangent T, with sin(phi) = r'/|p'| (clamped to [-1, 1]; where |r'| >= |p'|
   one sphere holds its neighbours and the circle shrinks to a point). Every ring is such a
   circle with `sides` vertices, e running over a rotation-minimising frame (double
   reflection, Wang et al. 2008) along the whole chain so that quads do not twist. Vertex
   normals are exact: cos(phi) e - sin(phi) T, the sphere's normal there.
2. **Resolution for a chord error.** `sides` (one count for the whole set) keeps every ring
   edge within half the chord error of its circle; along the curve, starting from a ring at
   every node, every interval is halved until the midpoints of its edges between rings and
   of its quads' diagonals lie within 0.7 of the chord error of the surface points at the
   middle parameter (for a surface that is locally quadratic, the error inside a triangle is
   at most 4/3 of that at its edge midpoints, so the whole mesh is within 0.93 of
   `chord_error` to first order; the margin covers higher orders and float32 storage).
   Where a curve bends tighter than its radius (or has a cusp) the envelope folds into the
   tube: the mesh keeps those sheets (they lie inside, hidden; the surface stays closed).
3. **Closed ends.** Each chain ends in the cap of its end sphere beyond the last ring
   (latitude rows down to a pole vertex, meridian steps within a quarter of the chord
   error), so every edge is shared by exactly two triangles. Triangles are wound
   counter-clockwise seen from outside (normals outward).

Per vertex: the colour spline's RGB (when the tubes have colour), every scalar spline's
value (`Tubes.values`), and the index of the chain (`tube`). Coordinates are those of the
tubes (RAS+ mm for streamlines).

Writers (`SAVERS`, used by `tubejax.save` by extension): binary little-endian PLY
(positions, normals, uchar colours, one float property per scalar with spaces in names
made underscores, int `tube`), Wavefront OBJ (``v x y z r g b`` with colours, ``vn``,
``f a//a b//b c//c``; OBJ has no scalars) and VTK XML PolyData `.vtp` (inline base64,
UInt64 headers: Points, Normals, Colors, one array per scalar, tube, Polys).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ._model import Tubes
from ._polylines import CHORD_FRACTION, chains

#: Fewest vertices per ring (a hexagon, the paper's coarsest tessellation).
MIN_SIDES = 6
#: Most vertices per ring.
MAX_SIDES = 512
#: Shares of the chord error: ring edges, cap meridian steps, and the midpoints checked
#: along the curve (edges between rings, quad diagonals).
RING_SHARE, CAP_SHARE, MIDPOINT_SHARE = 0.5, 0.25, 0.7
#: Ring vertices (samples x sides) per batch of chains: bounds the memory of one batch.
BATCH = 1 << 21
#: Shortest parameter interval between rings (a cusp, where the curve's speed vanishes,
#: stops the halving here).
MIN_INTERVAL = 2.0**-12


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: `vertices (V,3)`, unit `normals (V,3)`, `faces (F,3)` (vertex
    indices, counter-clockwise from outside), optional `colors (V,3)` in [0, 1], optional
    `values (V,K)` named `value_names`, `tube (V,)` the chain each vertex belongs to, and the
    `chord_error` it was built for."""

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    tube: np.ndarray
    chord_error: float
    colors: np.ndarray | None = None
    values: np.ndarray | None = None
    value_names: tuple = ()


# ---------------------------------------------------------------- frames


def any_normal(t: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each unit `t (n,3)`."""
    helper = np.where(np.abs(t[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0.0, 1.0, 0]]))
    u = np.cross(t, helper)
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def rotation_minimising_frames(points, tangents, first_normal):
    """Rotation-minimising frame along samples `points (n,S,3)` with unit `tangents (n,S,3)`,
    starting from `first_normal (n,3)`: `(u, v)` each `(n,S,3)`, v = T x u (double reflection,
    Wang et al. 2008). Repeated samples (padding) leave the frame as it is."""
    dot = lambda a, b: np.sum(a * b, axis=1, keepdims=True)  # noqa: E731

    def reflect(x, w, c):
        return x - np.where(c > 1e-30, 2.0 / np.maximum(c, 1e-30), 0.0) * dot(w, x) * w

    u = np.empty_like(tangents)
    u[:, 0] = first_normal
    for i in range(tangents.shape[1] - 1):
        w1 = points[:, i + 1] - points[:, i]
        c1 = dot(w1, w1)
        r_l, t_l = reflect(u[:, i], w1, c1), reflect(tangents[:, i], w1, c1)
        w2 = tangents[:, i + 1] - t_l
        r = reflect(r_l, w2, dot(w2, w2))
        r = r - dot(r, tangents[:, i + 1]) * tangents[:, i + 1]  # rounding: stay in the normal plane
        u[:, i + 1] = r / np.linalg.norm(r, axis=1, keepdims=True)
    return u, np.cross(tangents, u)


# ---------------------------------------------------------------- the surface


def _derivative(v0, d0, v1, d1, t):
    """d/dt of the cubic Hermite at `t (P,)`, per-point ends `(P, ...)`."""
    t = t.reshape((-1,) + (1,) * (np.ndim(v0) - 1))
    return (6 * t * t - 6 * t) * (v0 - v1) + (3 * t * t - 4 * t + 1) * d0 + (3 * t * t - 2 * t) * d1


def _curve(tubes: Tubes, seg: np.ndarray, t: np.ndarray) -> dict:
    """Centre, unit tangent, radius and sin(phi) of the characteristic circle at (seg, t)."""
    from ._polylines import _node_pairs, evaluate

    ev = evaluate(tubes, seg, t)
    ends = np.asarray(tubes.segments)[seg]
    dp = _derivative(*_node_pairs(tubes, "position", "tangent", ends), t)
    dr = _derivative(*_node_pairs(tubes, "radius", "radius_tangent", ends), t)
    speed = np.linalg.norm(dp, axis=1)
    tiny = 1e-12 * max(1.0, float(np.abs(ev["position"]).max()))
    # A zero tangent (a cusp): take the direction of the chord to a nearby parameter.
    step = np.where(t < 0.5, 1e-4, -1e-4)
    chord = np.sign(step)[:, None] * (evaluate(tubes, seg, t + step)["position"] - ev["position"])
    direction = np.where((speed > tiny)[:, None], dp, chord)
    unit = direction / np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-300)
    sin_phi = np.clip(np.where(speed > tiny, dr / np.where(speed > tiny, speed, 1.0), 0.0), -1.0, 1.0)
    return dict(position=ev["position"], tangent=unit, radius=np.maximum(ev["radius"], 0.0), sin_phi=sin_phi, color=ev["color"], values=ev["values"])


def ring_sides(radius: float, chord_error: float) -> int:
    """Vertices per ring so that a ring edge of a circle of `radius` is within
    `RING_SHARE * chord_error` of the circle (at least `MIN_SIDES`, at most `MAX_SIDES`)."""
    x = RING_SHARE * chord_error / max(radius, 1e-300)
    if x >= 1.0:
        return MIN_SIDES
    return int(np.clip(np.ceil(np.pi / np.arccos(1.0 - x)), MIN_SIDES, MAX_SIDES))


def _initial_rings(chain) -> tuple[np.ndarray, np.ndarray]:
    """A ring at every node of a chain: (segment, t) with t = 0, and the end's t = 1."""
    return np.r_[chain, chain[-1]], np.r_[np.zeros(len(chain)), 1.0]


def _interleave(rings):
    """Per chain its rings and the midpoints between them, ring, mid, ring, ..., ring:
    padded `(C, S)` arrays of (segment, t) and the real sample counts `(C,)`."""
    counts = np.array([2 * len(s) - 1 for s, _ in rings])
    width = int(counts.max())
    seg = np.empty((len(rings), width), np.int64)
    t = np.empty((len(rings), width))
    for k, (s, u) in enumerate(rings):
        end = np.where(s[1:] == s[:-1], u[1:], 1.0)  # a ring on the next segment is this one's t = 1
        ms = np.empty(len(s) * 2 - 1, np.int64)
        mt = np.empty(len(s) * 2 - 1)
        ms[0::2], mt[0::2] = s, u
        ms[1::2], mt[1::2] = s[:-1], 0.5 * (u[:-1] + end)
        seg[k], t[k] = np.pad(ms, (0, width - len(ms)), mode="edge"), np.pad(mt, (0, width - len(mt)), mode="edge")
    return seg, t, counts


def _rings(tubes: Tubes, seg, t, sides: int, half: bool = False) -> dict:
    """Ring vertices `(C, S, sides, 3)` and normals at padded samples `(C, S)`, along each
    chain's rotation-minimising frame; `half`: also the points at the half angles."""
    shape = seg.shape
    cv = _curve(tubes, seg.ravel(), t.ravel())
    p = cv["position"].reshape(shape + (3,))
    tan = cv["tangent"].reshape(shape + (3,))
    u, v = rotation_minimising_frames(p, tan, any_normal(tan[:, 0]))
    angles = 2 * np.pi * np.arange(sides) / sides
    r = cv["radius"].reshape(shape)[..., None, None]
    sin = cv["sin_phi"].reshape(shape)[..., None, None]
    cos = np.sqrt(1.0 - sin * sin)

    def at(a):
        e = np.cos(a)[None, None, :, None] * u[:, :, None] + np.sin(a)[None, None, :, None] * v[:, :, None]
        normal = cos * e - sin * tan[:, :, None]
        return p[:, :, None] + r * normal, normal

    out = dict(zip(("vertex", "normal"), at(angles)), curve=cv, u=u, v=v, tangent=tan, centre=p)
    if half:
        out["half"] = at(angles + np.pi / sides)[0]
    return out


def _refine(tubes: Tubes, rings: list, sides: int, tol: float) -> None:
    """Add a ring in the middle of every interval whose midpoint checks (module docstring)
    exceed `tol`, until none does or intervals reach `MIN_INTERVAL`; `rings` in place."""
    todo = list(range(len(rings)))
    while todo:
        seg, t, counts = _interleave([rings[k] for k in todo])
        ring = _rings(tubes, seg, t, sides, half=True)
        x, h = ring["vertex"], ring["half"]
        a, mid, b = x[:, 0:-2:2], x[:, 1:-1:2], x[:, 2::2]
        along = np.linalg.norm(mid - 0.5 * (a + b), axis=-1).max(-1)
        diagonal = np.linalg.norm(h[:, 1:-1:2] - 0.5 * (a + np.roll(b, -1, axis=2)), axis=-1).max(-1)
        err = np.maximum(along, diagonal)  # (C, intervals)
        again = []
        for row, (k, cnt) in enumerate(zip(todo, counts)):
            s, u = rings[k]
            split = np.flatnonzero((err[row, : (cnt - 1) // 2] > tol) & (t[row, 1:cnt:2] - u[:-1] >= MIN_INTERVAL))
            if len(split):
                order = np.argsort(np.r_[np.arange(len(s)), split + 0.5], kind="stable")
                rings[k] = (np.r_[s, s[split]][order], np.r_[u, t[row, 2 * split + 1]][order])
                again.append(k)
        todo = again


def _batches(chain_list, sides: int):
    """Chain indices in batches of about `BATCH` ring vertices at the first sampling (chains
    of similar segment counts together, so padding stays small)."""
    size = np.array([2 * len(c) + 1 for c in chain_list])
    order = np.argsort(size, kind="stable")
    batch, widest = [], 0
    for k in order:
        batch.append(int(k))
        widest = max(widest, int(size[k]))
        if widest * len(batch) * sides >= BATCH:
            yield batch
            batch, widest = [], 0
    if batch:
        yield batch


def tessellate(tubes: Tubes, chord_error: float | None = None) -> Mesh:
    """The closed swept-sphere surface of `tubes` within `chord_error` (default
    `CHORD_FRACTION` of the median radius), as a `Mesh` (module docstring)."""
    radius = np.asarray(tubes.radius, np.float64)
    if chord_error is None:
        chord_error = CHORD_FRACTION * float(np.median(radius))
    if not (np.isfinite(chord_error) and chord_error > 0):
        raise ValueError(f"chord error must be a positive number, got {chord_error}")
    chain_list = chains(tubes)
    sides = ring_sides(float(radius.max()), chord_error)
    # Cap rows: meridian steps whose chords are within CAP_SHARE of the chord error.
    step = 2.0 * np.arccos(max(1.0 - CAP_SHARE * chord_error / max(float(radius.max()), 1e-300), -1.0))
    bands = int(np.clip(np.ceil(np.pi / max(step, 1e-9)), 2, MAX_SIDES))
    pieces = []
    for batch in _batches(chain_list, sides):
        rings = [_initial_rings(chain_list[k]) for k in batch]
        _refine(tubes, rings, sides, MIDPOINT_SHARE * chord_error)
        pieces.append((batch, _chain_meshes(tubes, rings, sides, bands)))
    return _join(pieces, len(chain_list), chord_error, tubes.value_names)


def _cap(ring: dict, k: int, end: int, sign: float, sides: int, bands: int):
    """Rows of chain `k`'s end cap at sample `end` (sign -1: the start, +1: the end): the end
    sphere's latitudes psi from the last ring's phi to the pole at sign * T, `bands - 1` rows
    of vertices and normals `(bands - 1, sides, 3)`, then the pole's vertex and normal."""
    cv = ring["curve"]
    width = ring["centre"].shape[1]
    phi = np.arcsin(cv["sin_phi"][k * width + end])
    psi = phi + (-sign * np.pi / 2 - phi) * np.arange(1, bands) / bands
    angles = 2 * np.pi * np.arange(sides) / sides
    e = np.cos(angles)[:, None] * ring["u"][k, end] + np.sin(angles)[:, None] * ring["v"][k, end]
    tangent = ring["tangent"][k, end]
    normal = np.cos(psi)[:, None, None] * e[None] - np.sin(psi)[:, None, None] * tangent
    centre, r = ring["centre"][k, end], cv["radius"][k * width + end]
    return centre + r * normal, normal, centre + r * sign * tangent, sign * tangent


def _chain_meshes(tubes: Tubes, rings: list, sides: int, bands: int) -> list[dict]:
    """Vertex and face arrays of each chain (its `rings`): start cap rows, rings, end cap
    rows, then the two poles; colour and values from the sample each row stands at."""
    seg, t, counts = _interleave(rings)  # the frames as the checks had them
    ring = _rings(tubes, seg, t, sides)
    cv = ring["curve"]
    attrs = {k: None if cv[k] is None else cv[k].reshape(seg.shape + (-1,)) for k in ("color", "values")}
    out = []
    for k, cnt in enumerate(counts):
        keep = np.arange(0, cnt, 2)  # the rings: even samples (odd ones are the checked midpoints)
        v0, n0, p0, pn0 = _cap(ring, k, 0, -1.0, sides, bands)
        v1, n1, p1, pn1 = _cap(ring, k, cnt - 1, 1.0, sides, bands)
        vert = np.concatenate([v0[::-1].reshape(-1, 3), ring["vertex"][k, keep].reshape(-1, 3), v1.reshape(-1, 3), p0[None], p1[None]])
        norm = np.concatenate([n0[::-1].reshape(-1, 3), ring["normal"][k, keep].reshape(-1, 3), n1.reshape(-1, 3), pn0[None], pn1[None]])
        rows = np.r_[np.zeros(bands - 1, np.int64), keep, np.full(bands - 1, cnt - 1)]  # the sample of each row
        src = np.r_[np.repeat(rows, sides), 0, cnt - 1]
        out.append(dict(vertices=vert, normals=norm, faces=_grid_faces(len(rows), sides), colors=None if attrs["color"] is None else attrs["color"][k, src], values=None if attrs["values"] is None else attrs["values"][k, src]))
    return out


def _grid_faces(rows: int, sides: int) -> np.ndarray:
    """Triangles of `rows` rings of `sides` vertices (row-major, rows along +T, angles
    counter-clockwise about T), closed by fans to a pole before the first row (vertex
    `rows * sides`) and after the last (`rows * sides + 1`); wound outward."""
    i = np.arange(rows - 1)[:, None]
    j = np.arange(sides)[None, :]
    jn = (j + 1) % sides
    a, b, c, d = i * sides + j, (i + 1) * sides + j, (i + 1) * sides + jn, i * sides + jn
    quads = np.stack([np.stack([a, c, b], -1), np.stack([a, d, c], -1)], axis=2).reshape(-1, 3)
    first, last = rows * sides, rows * sides + 1
    j = np.arange(sides)
    fan0 = np.stack([np.full(sides, first), (j + 1) % sides, j], axis=1)
    top = (rows - 1) * sides
    fan1 = np.stack([top + j, top + (j + 1) % sides, np.full(sides, last)], axis=1)
    return np.concatenate([fan0, quads, fan1]).astype(np.int64)


def _join(pieces, n_chains: int, chord_error: float, names) -> Mesh:
    """One `Mesh` from the per-chain arrays, chains in their original order."""
    per_chain = [None] * n_chains
    for batch, meshes in pieces:
        for k, m in zip(batch, meshes):
            per_chain[k] = m
    offsets = np.cumsum([0] + [len(m["vertices"]) for m in per_chain[:-1]])
    cat = lambda key: None if per_chain[0][key] is None else np.concatenate([m[key] for m in per_chain])  # noqa: E731
    return Mesh(
        vertices=cat("vertices"),
        normals=cat("normals"),
        faces=np.concatenate([m["faces"] + o for m, o in zip(per_chain, offsets)]),
        tube=np.concatenate([np.full(len(m["vertices"]), k, np.int32) for k, m in enumerate(per_chain)]),
        chord_error=float(chord_error),
        colors=None if cat("colors") is None else np.clip(cat("colors"), 0.0, 1.0),
        values=cat("values"),
        value_names=tuple(names) if per_chain[0]["values"] is not None else (),
    )


# ---------------------------------------------------------------- writers


def _rgb8(colors: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.clip(colors, 0, 1) * 255), 0, 255).astype(np.uint8)


def ply_name(name: str) -> str:
    """A scalar's name as a PLY property (PLY names are single tokens)."""
    return "_".join(name.split())


def write_ply(path, mesh: Mesh) -> None:
    """Binary little-endian PLY (module docstring), atomically."""
    from .io import atomic_write

    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if mesh.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    fields += [(ply_name(n), "<f4") for n in mesh.value_names] + [("tube", "<i4")]
    names = [f for f, _ in fields]
    if len(set(names)) != len(names):
        raise ValueError(f"cannot write {path}: scalar names collide as PLY properties: {names}")
    vert = np.empty(len(mesh.vertices), dtype=fields)
    for axis, key in enumerate("xyz"):
        vert[key] = mesh.vertices[:, axis]
        vert["n" + key] = mesh.normals[:, axis]
    if mesh.colors is not None:
        rgb = _rgb8(mesh.colors)
        vert["red"], vert["green"], vert["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    for k, name in enumerate(mesh.value_names):
        vert[ply_name(name)] = mesh.values[:, k]
    vert["tube"] = mesh.tube
    face = np.empty(len(mesh.faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face["n"], face["v"] = 3, mesh.faces
    kinds = {"<f4": "float", "u1": "uchar", "<i4": "int"}
    header = ["ply", "format binary_little_endian 1.0", "comment tubejax swept-sphere tubes", f"comment chord_error {mesh.chord_error!r}", f"element vertex {len(vert)}"]
    header += [f"property {kinds[k]} {f}" for f, k in fields]
    header += [f"element face {len(face)}", "property list uchar int vertex_indices", "end_header"]
    with atomic_write(path) as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii", "replace"))
        fh.write(vert.tobytes())
        fh.write(face.tobytes())


def write_obj(path, mesh: Mesh) -> None:
    """Wavefront OBJ (module docstring), atomically."""
    from .io import atomic_write

    with atomic_write(path, "w") as fh:
        fh.write(f"# tubejax swept-sphere tubes, chord error {mesh.chord_error!r}\n")
        v = mesh.vertices if mesh.colors is None else np.concatenate([mesh.vertices, mesh.colors], axis=1)
        np.savetxt(fh, v, fmt="v" + " %.9g" * v.shape[1])
        np.savetxt(fh, mesh.normals, fmt="vn %.7g %.7g %.7g")
        f = mesh.faces + 1
        np.savetxt(fh, np.repeat(f, 2, axis=1), fmt="f %d//%d %d//%d %d//%d")


def _vtk_array(data: np.ndarray, vtk_type: str, name: str | None = None, components: int = 1) -> str:
    raw = np.ascontiguousarray(data).tobytes()
    payload = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
    label = "" if name is None else f" Name={quoteattr(name)}"
    return f'<DataArray type="{vtk_type}"{label} NumberOfComponents="{components}" format="binary">{payload}</DataArray>'


def write_vtp(path, mesh: Mesh) -> None:
    """VTK XML PolyData (module docstring), atomically."""
    from .io import atomic_write

    point_data = [_vtk_array(mesh.normals.astype("<f4"), "Float32", "Normals", 3)]
    if mesh.colors is not None:
        point_data.append(_vtk_array(_rgb8(mesh.colors), "UInt8", "Colors", 3))
    point_data += [_vtk_array(mesh.values[:, k].astype("<f4"), "Float32", name) for k, name in enumerate(mesh.value_names)]
    point_data.append(_vtk_array(mesh.tube.astype("<i4"), "Int32", "tube"))
    offsets = 3 * np.arange(1, len(mesh.faces) + 1, dtype="<i8")
    xml = [
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        "<PolyData>",
        f'<Piece NumberOfPoints="{len(mesh.vertices)}" NumberOfVerts="0" NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="{len(mesh.faces)}">',
        '<PointData Normals="Normals">',
        *point_data,
        "</PointData>",
        "<Points>",
        _vtk_array(mesh.vertices.astype("<f4"), "Float32", None, 3),
        "</Points>",
        "<Polys>",
        _vtk_array(mesh.faces.astype("<i8"), "Int64", "connectivity"),
        _vtk_array(offsets, "Int64", "offsets"),
        "</Polys>",
        "</Piece>",
        "</PolyData>",
        "</VTKFile>",
    ]
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(xml) + "\n")


WRITERS = {".ply": write_ply, ".obj": write_obj, ".vtp": write_vtp}


def save_mesh(path, tubes: Tubes, chord_error: float | None = None) -> Mesh:
    """Tessellate `tubes` (`tessellate`) and write the mesh to `path` by extension (`WRITERS`)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITERS:
        raise ValueError(f"cannot write {path}: unknown mesh extension {ext!r}; known: {', '.join(WRITERS)}")
    mesh = tessellate(tubes, chord_error)
    WRITERS[ext](path, mesh)
    return mesh
