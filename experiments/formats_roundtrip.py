"""Data back where it came from: a tractogram with per-point scalars through fit and every format.

1. **Scalars and a scanner affine**: `tubejax.flows.tractography` (300 streamlines,
   15,000 points) with its FA-like `value` as ``fa`` and a smooth ``md`` per point, in a
   `.trk` written by nibabel with a non-identity affine (LAS, 1.25 x 1.25 x 1.5 mm voxels,
   a shear). `tubejax.fit.fit_file` at 0.25 mm into `.trk`, `.tck`, `.npz`; then read back
   by nibabel (header fields equal?), DIPY's `is_header_compatible`, `tubejax.load`
   (exact restore: largest difference to the `.npz` tubes), and the scalars' errors
   (largest, and RMS against the scalar's spread, at the nearest of 400 dense samples per
   segment, independent of the fitter).
2. **Meshes**: the fitted tubes as PLY / OBJ / VTP at chord errors of 2, 5 and 10% of the
   median radius: vertices, triangles, bytes, seconds, and the distance of 3,000 points on
   the triangles from the swept-sphere surface (`tubejax.reference.tube_distance`) as a
   fraction of the chord error asked for (`mesh_error`), with the tightest bend of the
   fitted curves against their radius (where a curve bends tighter than its radius, the
   envelope folds into the tube).
3. **A real file**: DIPY's fornix (`tracks300.trk`) -> fit -> `.trk`: header compatible
   with the input (DIPY), sizes.

Writes `experiments/out/formats_roundtrip.json` (`--record`: `docs/data/formats_roundtrip.json`,
whose figures the generated blocks of `docs/formats.md` show).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from _common import OUT, metadata, out_path, parser, write_json
from _docs import block, count, load_range, num, table

NAME = "formats_roundtrip"
TOL = 0.25
AFFINE = np.array([[-1.25, 0.0, 0.1, 90.0], [0.0, 1.25, 0.0, -126.0], [0.0, 0.0, 1.5, -72.0], [0.0, 0.0, 0.0, 1.0]])
CHORD_FRACTIONS = (0.02, 0.05, 0.1)


def write_input(path: Path, streamlines: int, seed: int) -> None:
    from nibabel.streamlines import Field, Tractogram, TrkFile

    from tubejax import flows

    pl = flows.tractography(seed=seed).subset(range(streamlines))
    fa = [v.astype(np.float32)[:, None] for v in pl.value]
    md = [(1e-3 * (1 + 0.2 * np.sin(0.05 * np.arange(len(p)))))[:, None].astype(np.float32) for p in pl.points]
    header = {Field.VOXEL_TO_RASMM: AFFINE, Field.DIMENSIONS: np.array([145, 174, 145]), Field.VOXEL_SIZES: np.array([1.25, 1.25, 1.5]), Field.VOXEL_ORDER: b"LAS"}
    tract = Tractogram([p.astype(np.float32) for p in pl.points], data_per_point={"fa": fa, "md": md}, affine_to_rasmm=np.eye(4))
    TrkFile(tract, header=header).save(str(path))


def header_equal(a: Path, b: Path) -> dict:
    import nibabel as nib
    from nibabel.streamlines import Field

    ha, hb = nib.streamlines.load(str(a), lazy_load=True).header, nib.streamlines.load(str(b), lazy_load=True).header
    out = {k: bool(np.array_equal(ha[k], hb[k])) for k in (Field.VOXEL_TO_RASMM, Field.DIMENSIONS, Field.VOXEL_SIZES, Field.VOXEL_ORDER)}
    try:
        from dipy.io.utils import is_header_compatible

        out["dipy_is_header_compatible"] = bool(is_header_compatible(str(a), str(b)))
    except ImportError:
        out["dipy_is_header_compatible"] = None
    return out


def scalar_errors(tubes, polylines) -> dict:
    """Per scalar: the largest and RMS difference between each input point's value and the
    fitted spline at the nearest of 400 samples per segment, and the scalar's spread."""
    from tubejax import chains, evaluate

    names = polylines.scalar_names
    order = [tubes.value_names.index(n) for n in names]
    res, table = [], polylines.scalar_table()
    for k, chain in enumerate(chains(tubes)):
        seg = np.repeat(chain, 401)
        t = np.tile(np.linspace(0, 1, 401), len(chain))
        ev = evaluate(tubes, seg, t)
        j = ((polylines.points[k][:, None] - ev["position"][None]) ** 2).sum(-1).argmin(1)
        res.append(ev["values"][j][:, order] - table[k])
    res = np.concatenate(res)
    spread = np.concatenate(table).std(0)
    return {n: dict(max=float(np.abs(res[:, i]).max()), rms=float(np.sqrt((res[:, i] ** 2).mean())), std=float(spread[i])) for i, n in enumerate(names)}


def mesh_error(tubes, mesh, samples: int, seed: int) -> dict:
    """Swept-sphere distance d (min over t of |x - p(t)| - r(t)) of random points on the
    triangles, over the chord error: the largest |d| of points outside or within one chord
    error inside, and the fraction of points deeper inside (sheets of the envelope that
    fold into the tube where it bends tighter than its radius: hidden, not an error of the
    visible surface)."""
    from tubejax import chains
    from tubejax.reference import Segments, tube_distance

    rng = np.random.default_rng(seed)
    faces = mesh.faces[rng.choice(len(mesh.faces), samples, replace=False)]
    pts = np.einsum("fk,fkd->fd", rng.dirichlet([1, 1, 1], samples), mesh.vertices[faces])
    tube = mesh.tube[faces[:, 0]]
    best = np.full(samples, np.inf)
    for c, chain in enumerate(chains(tubes)):
        sel = np.flatnonzero(tube == c)
        for s in chain if len(sel) else ():
            best[sel] = np.minimum(best[sel], tube_distance(pts[sel], Segments.from_tubes(tubes, np.full(len(sel), s)), samples=257))
    d = best / mesh.chord_error
    deep = d < -1.0
    return dict(max_abs_error_over_chord_error=float(np.abs(d[~deep]).max()), outside_max_over_chord_error=float(max(d.max(), 0.0)), folded_fraction=float(deep.mean()))


def tightest_bend(tubes, samples: int = 512) -> float:
    """Smallest radius of curvature of the centre curves over the tube radius there."""
    from tubejax import evaluate

    m = tubes.num_segments
    t = np.linspace(0.0, 1.0, samples + 1)
    seg = np.repeat(np.arange(m), samples + 1)
    ev = evaluate(tubes, seg, np.tile(t, m))
    p = ev["position"].reshape(m, samples + 1, 3)
    d1 = np.gradient(p, t, axis=1)
    d2 = np.gradient(d1, t, axis=1)
    curvature = np.linalg.norm(np.cross(d1, d2), axis=2) / np.maximum(np.linalg.norm(d1, axis=2), 1e-300) ** 3
    return float((1.0 / np.maximum(curvature, 1e-300) / np.maximum(ev["radius"].reshape(m, -1), 1e-300)).min())


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    import tubejax as tj
    from tubejax.fit import fit_file
    from tubejax.io import load_polylines
    from tubejax.mesh import WRITERS, tessellate

    work = Path(os.environ.get("TMPDIR", "/tmp")) / "tubejax-formats"
    work.mkdir(parents=True, exist_ok=True)
    streamlines = 30 if quick else 300
    config = dict(quick=quick, tolerance=TOL, streamlines=streamlines, chord_fractions=list(CHORD_FRACTIONS))
    result = dict(metadata(config, seed), load_average_start=list(os.getloadavg()))
    src = work / "input.trk"
    write_input(src, streamlines, seed)
    polylines = load_polylines(src)
    fits = {}
    for ext in (".trk", ".tck", ".npz"):
        dst = work / f"fit{ext}"
        for stale in (dst, dst.with_name(dst.name + ".parts")):
            if stale.is_file():
                stale.unlink()
        t0 = time.perf_counter()
        totals = fit_file(src, dst, TOL, progress=False)
        fits[ext] = dict(seconds=time.perf_counter() - t0, bytes=dst.stat().st_size, nodes=totals.nodes, within_tolerance=totals.within_tolerance, value_max_error=totals.value_max_error, save_options=totals.info.get("save_options"))
    a, b = tj.load(work / "fit.npz"), tj.load(work / "fit.trk")
    order = [b.value_names.index(n) for n in a.value_names]
    restore = {}
    for k in ("position", "tangent", "radius", "radius_tangent", "values", "value_tangent"):
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        restore[k] = float(np.abs(x - (y[:, order] if k.startswith("value") else y)).max())  # a .trk gives its scalars sorted by name
    result["synthetic"] = dict(
        input_points=polylines.num_points,
        input_bytes=src.stat().st_size,
        fits=fits,
        header=header_equal(src, work / "fit.trk"),
        restore_max_difference=restore,
        position_scale=float(np.abs(np.asarray(a.position)).max()),
        scalars=scalar_errors(tj.load(work / "fit.npz", dtype=np.float64), polylines),
    )
    print(result["synthetic"])
    meshes = {}
    tubes = tj.load(work / "fit.npz", dtype=np.float64)
    median_radius = float(np.median(np.asarray(tubes.radius)))
    for frac in CHORD_FRACTIONS[:1] if quick else CHORD_FRACTIONS:
        t0 = time.perf_counter()
        mesh = tessellate(tubes, frac * median_radius)
        row = dict(tessellate_seconds=time.perf_counter() - t0, vertices=len(mesh.vertices), triangles=len(mesh.faces), **mesh_error(tubes, mesh, 500 if quick else 3000, seed))
        for ext, write in WRITERS.items():
            path = work / f"fit_{frac}{ext}"
            t0 = time.perf_counter()
            write(path, mesh)
            row[ext] = dict(seconds=time.perf_counter() - t0, bytes=path.stat().st_size)
        meshes[str(frac)] = row
        print(frac, row)
    result["meshes"] = dict(median_radius=median_radius, tightest_bend_over_radius=tightest_bend(tubes), by_chord_fraction=meshes)
    from tubejax.bench import fornix

    if fornix() is not None:
        from dipy.data import get_fnames

        fx = Path(get_fnames(name="fornix"))
        dst = work / "fornix_fit.trk"
        if dst.exists():
            dst.unlink()
        t0 = time.perf_counter()
        totals = fit_file(fx, dst, TOL, progress=False)
        result["fornix"] = dict(seconds=time.perf_counter() - t0, input_bytes=fx.stat().st_size, bytes=dst.stat().st_size, nodes=totals.nodes, input_points=totals.input_points, header=header_equal(fx, dst))
        print(result["fornix"])
    result["load_average_end"] = list(os.getloadavg())
    write_json(NAME, result, out)
    return result


_FIELDS = {"voxel_to_rasmm": "affine", "dimensions": "dimensions", "voxel_sizes": "voxel sizes", "voxel_order": "voxel order"}
_RESTORED = {"tangent": "tangents", "radius": "radii", "radius_tangent": "radius tangents", "values": "scalars", "value_tangent": "scalar tangents"}


def _words(names) -> str:
    names = list(names)
    return ", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else "".join(names)


def _header_result(header: dict) -> str:
    same = [v for k, v in _FIELDS.items() if header[k]]
    differ = [v for k, v in _FIELDS.items() if not header[k]]
    text = f"{_words(same)} equal to the input's" + (f", {_words(differ)} DIFFERENT" if differ else "")
    dipy = {True: "DIPY's `is_header_compatible(input, output)` holds", False: "DIPY's `is_header_compatible(input, output)` FAILS", None: "DIPY not installed"}
    return f"{text}; {dipy[header['dipy_is_header_compatible']]}"


@block("scalars")
def doc_scalars(d: dict) -> str:
    syn, cfg = d["synthetic"], d["config"]
    fa, md = syn["scalars"]["fa"], syn["scalars"]["md"]
    reported = syn["fits"][".npz"]["value_max_error"]
    agree = max(abs(reported[k] - syn["scalars"][k]["max"]) / reported[k] for k in reported)
    return (
        f"Synthetic tractogram (`flows.tractography`, {count(cfg['streamlines'])} streamlines, {count(syn['input_points'])} points, FA-like `fa`,\n"
        f"smooth `md`), fitted at {cfg['tolerance']} mm to {count(syn['fits']['.npz']['nodes'])} nodes: `fa` largest error {num(fa['max'])}, RMS {num(fa['rms'])}\n"
        f"against its spread (standard deviation) of {num(fa['std'])}; `md` largest {num(md['max'])}, RMS {num(md['rms'])} against\n"
        f"{num(md['std'])} (the experiment's independent check at 400 samples per segment agrees with the\n"
        f"reported maxima within {agree:.1%}; `{d['command']}`)."
    )


@block("headers")
def doc_headers(d: dict) -> str:
    fx = d.get("fornix")
    fornix = f"; likewise for DIPY's fornix (`tracks300.trk`, {count(fx['input_points'])} points, {count(fx['nodes'])} nodes): {_header_result(fx['header'])}" if fx else "; DIPY's fornix not measured (DIPY's data not installed)"
    return (
        "Measured: the synthetic tractogram in a `.trk` with a non-identity affine (LAS,\n"
        f"1.25 x 1.25 x 1.5 mm voxels, a shear), fitted to `.trk`: {_header_result(d['synthetic']['header'])}{fornix}."
    )


@block("restore")
def doc_restore(d: dict) -> str:
    syn = d["synthetic"]
    diff = syn["restore_max_difference"]
    same = [v for k, v in _RESTORED.items() if diff[k] == 0]
    other = [f"{v} within {num(diff[k])}" for k, v in _RESTORED.items() if diff[k] != 0]
    return (
        f"Measured on the synthetic tractogram: {_words(same)} identical to the `.npz`{''.join('; ' + o for o in other)}, positions within\n"
        f"{num(diff['position'])} mm (float32 storage through the affine, coordinates up to {syn['position_scale']:.0f} mm)."
    )


@block("meshes")
def doc_meshes(d: dict) -> str:
    m, syn = d["meshes"], d["synthetic"]
    rows = []
    for frac, r in m["by_chord_fraction"].items():
        files = [f"{num(r[e]['seconds'])} s, {r[e]['bytes'] / 1e6:.0f} MB" for e in (".ply", ".obj", ".vtp")]
        label = f"{float(frac):.0%}" + (" (default)" if float(frac) == 0.05 else "")
        rows.append([label, count(r["vertices"]), count(r["triangles"]), f"{num(r['tessellate_seconds'])} s", *files, num(r["max_abs_error_over_chord_error"])])
    folded = [r["folded_fraction"] for r in m["by_chord_fraction"].values()]
    head = ["chord error (of the median radius)", "vertices", "triangles", "tessellate", "PLY write, size", "OBJ write, size", "VTP write, size", "largest error (of the chord error)"]
    return (
        f"The fitted synthetic tractogram ({count(d['config']['streamlines'])} tubes, {count(syn['fits']['.npz']['nodes'])} nodes, median radius {m['median_radius']:.2f} mm, the default\n"
        f"for streamlines without radius), `{d['command']}` at load average {load_range(d)} on the 2 shared cores:\n\n"
        + table(head, rows)
        + "\n\nPLY is the compact and fast one; OBJ is text. "
        f"{num(100 * min(folded))}% to {num(100 * max(folded))}% of the sampled triangle points lie\n"
        f"on folded sheets: the fitted curves of this set bend, at their tightest, with a radius of\n"
        f"curvature of {num(m['tightest_bend_over_radius'])} of the tube radius (near-cusps the fit leaves within its tolerance)."
    )


if __name__ == "__main__":
    args = parser(__doc__, record=True).parse_args()
    main(seed=args.seed, quick=args.quick, out=out_path(args, NAME) or OUT / f"{NAME}.json")
