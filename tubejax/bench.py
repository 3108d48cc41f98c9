"""Benchmarks that print figures (never assert times): `tubejax bench intersect` (or
`python -m tubejax.bench intersect`; one command line, `tubejax/commands/bench.py`).

`scale`: `tubejax.trace` through its BVH, the compute-shader BVH frame and Embree on the same
furball scenes and cameras (1e3 to 1e5 segments at 512x512, and the 787,327-segment furball
at 1920x1080), rays/s and ratios to Embree, BVH build time and memory.

`fit`: fitting under a tolerance, the fitter and its baselines (DIPY's compress_streamlines,
splprep, RDP, Catmull-Rom) on the fornix and a synthetic tractogram: time, points/s, node
counts, errors, nodes over DIPY's points and over splprep's knots.

`grad`: gradient / forward time of `tubejax.trace`, eager (the host search through the BVH) and
jitted (the in-program search) (`bench_grad`).

`intersect`: ray / sub-segment tests per second of the JAX kernel on random pairs (rays
aimed near random curved sub-segments, about half of them hitting), for float32 and
float64 and a few iteration counts; the ratio is against float32 at the default count,
run in the same process.
"""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ._constants import ITERATIONS


def random_pairs(n: int, seed: int = 0, dtype=np.float32):
    """`n` (ray, sub-segment) pairs: curved quadratics of size ~1, radius 0.05..0.3, rays from
    distance ~5 aimed at a point near the curve (half within the radius)."""
    rng = np.random.default_rng(seed)
    ctrl = rng.normal(0, 0.6, (n, 3, 3))
    rad = rng.uniform(0.05, 0.3, (n, 3))
    t = rng.uniform(0, 1, n)
    s = 1 - t
    target = (s * s)[:, None] * ctrl[:, 0] + (2 * s * t)[:, None] * ctrl[:, 1] + (t * t)[:, None] * ctrl[:, 2]
    target += rng.normal(0, 0.2, (n, 3))
    d = rng.normal(0, 1, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = target - 5 * d
    return tuple(a.astype(dtype) for a in (o, d, ctrl, rad))


def _time(fn, args, repeat):
    out = fn(*args)
    out.distance.block_until_ready()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(*args).distance.block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_intersect(n: int = 200_000, iterations=(5, ITERATIONS, 20), repeat: int = 3) -> list[dict]:
    import jax

    from ._intersect import intersect

    rows = []
    for dtype in (np.float32, np.float64):
        args = random_pairs(n, dtype=dtype)
        with jax.enable_x64(dtype == np.float64):
            for it in iterations:
                fn = jax.jit(jax.vmap(lambda o, d, c, r, it=it: intersect(o, d, c, r, iterations=it)))
                jargs = tuple(jax.numpy.asarray(a) for a in args)
                sec = _time(fn, jargs, repeat)
                rows.append({"dtype": np.dtype(dtype).name, "iterations": it, "pairs": n, "seconds": sec, "tests_per_second": n / sec})
    base = next(r for r in rows if r["dtype"] == "float32" and r["iterations"] == ITERATIONS)["tests_per_second"]
    print(f"{'dtype':8s} {'iters':>5s} {'pairs':>8s} {'seconds':>8s} {'tests/s':>12s} {'ratio':>6s}")
    for r in rows:
        r["ratio_to_float32_default"] = r["tests_per_second"] / base
        print(f"{r['dtype']:8s} {r['iterations']:5d} {r['pairs']:8d} {r['seconds']:8.3f} {r['tests_per_second']:12.4g} {r['ratio_to_float32_default']:6.2f}")
    return rows


def bench_trace(n: int = 100_000, segments: int = 10_000, **_) -> dict:
    """`n` camera rays against a furball of `segments` segments through `tubejax.trace`:
    wall time, rays per second and the process's peak resident memory (bounded by the
    chunk sizes, not by rays x segments)."""
    import resource

    from . import datasets, orbit_camera, trace

    tubes = datasets.furball(n_tubes=max(1, segments // 100), n_segments=segments, seed=0)
    side = int(np.ceil(np.sqrt(n)))
    cam = orbit_camera(tubes, width=side, height=side)
    o, d = cam.rays()
    o, d = o[:n], d[:n]
    t0 = time.perf_counter()
    step = max(1, n // 16384)  # compile once: a full chunk of rays spread over the image
    res = trace(o[::step][:16384], d[::step][:16384], tubes)
    t1 = time.perf_counter()
    res = trace(o, d, tubes, progress=True)
    t2 = time.perf_counter()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    row = {"rays": n, "segments": tubes.num_segments, "compile_and_first_chunk_s": t1 - t0, "seconds": t2 - t1, "rays_per_second": n / (t2 - t1), "hit_fraction": float(res.hit.mean()), "peak_rss_mib": rss}
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
    return row


def bench_render(n: int = 100_000, segments: int = 10_000, frames: int | None = None, jax_frames: int = 2, methods=("bisection",), adaptive=None, protocol="furball", quick=False, **_) -> list[dict]:
    """Frame times of the GLSL renderer and the JAX reference renderer, in one run.

    Furball of `segments` segments, square frames of about `n` pixels, orbits of `frames`
    frames (evenly spaced angles) from the paper's far and close distances. GLSL: offscreen,
    draw + glFinish per frame, with the full fragment shader and with an empty one (discards
    everything; isolates the geometry stages, as in the paper). JAX: `render_raster` on
    `jax_frames` frames per view (after a compile frame; 0 skips it). `methods`: the
    intersection methods to time (each at its default iteration count), in turn. Ratio: mean
    time per frame over GLSL's with the full fragment shader of the first method, same views.
    `adaptive` (a pixel fraction): each halving method is also timed as
    `tubejax.methods.adaptive(method, pixel angle, adaptive)` with 30 as the upper limit
    (named `<method>+adaptive(<f>px)`). `protocol="paper"` runs the paper's benchmark instead
    (`bench_render_paper`; `quick`: 1 frame per orbit).
    """
    if protocol == "paper":
        return bench_render_paper(quick=bool(quick), frames=frames)
    frames = 8 if frames is None else frames
    import moderngl

    from . import datasets, orbit_camera
    from .gl import TubeRenderer, default_context
    from .render import render_raster

    tubes = datasets.furball(n_tubes=max(1, segments // 100), n_segments=segments, seed=0)
    side = max(16, int(round(np.sqrt(n))))
    ctx = default_context()
    print(f"GL: {ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']}), moderngl {moderngl.__version__}; "
          f"furball {tubes.num_segments} segments, {side}x{side} px, {frames} frames per orbit")
    rows = []
    print(f"{'method':14s} {'renderer':10s} {'view':5s} {'mode':6s} {'frames':>6s} {'mean ms':>9s} {'median':>9s} {'min':>9s} {'max':>9s} {'Mfrag/s':>8s} {'ratio':>6s}")
    base = {}
    runs = list(methods)
    if adaptive is not None:
        from .methods import adaptive as make_adaptive

        pixel_angle = 2 * np.tan(np.radians(45.0) / 2) / side  # orbit_camera's default fov
        runs += [make_adaptive(m, pixel_angle=pixel_angle, fraction=adaptive) for m in methods if m not in ("newton", "sphere_tracing")]
    for method, view in [(m, v) for m in runs for v in ("far", "close")]:
        renderer = TubeRenderer(tubes, ctx=ctx, method=method)
        label = method if isinstance(method, str) else method.name
        if not isinstance(method, str):  # an adaptive method: 30 halvings at most
            renderer.iterations = 30
        cams = [orbit_camera(tubes, angle=360.0 * k / frames, view=view, width=side, height=side) for k in range(frames)]
        gl_rows = {}
        for mode in ("shade", "empty"):
            ms = 1e3 * renderer.time_frames(cams, mode=mode)
            gl_rows[mode] = {"renderer": "glsl", "view": view, "mode": mode, "frames": frames, "mean_ms": ms.mean(), "median_ms": float(np.median(ms)), "min_ms": ms.min(), "max_ms": ms.max(), "frame_ms": ms.tolist()}
        if jax_frames > 0:
            render_raster(tubes, cams[0], method=method, iterations=renderer.iterations)  # compile (one chunk shape for all frames)
        jms, nfrag = [], 0
        for cam in cams[:jax_frames]:
            st = {}
            t0 = time.perf_counter()
            render_raster(tubes, cam, stats=st, method=method, iterations=renderer.iterations)
            jms.append(1e3 * (time.perf_counter() - t0))
            nfrag += st["fragments"]
        jms = np.asarray(jms)
        jax_rows = []
        if len(jms):
            jax_rows.append({"renderer": "jax", "view": view, "mode": "shade", "frames": len(jms), "mean_ms": jms.mean(), "median_ms": float(np.median(jms)), "min_ms": jms.min(), "max_ms": jms.max(), "frame_ms": jms.tolist(), "fragments_per_second": nfrag / (jms.sum() / 1e3)})
        base.setdefault(view, gl_rows["shade"]["mean_ms"])
        for r in [gl_rows["shade"], gl_rows["empty"], *jax_rows]:
            r["method"] = label
            r["iterations"] = renderer.iterations
            r["ratio_to_glsl_shade"] = r["mean_ms"] / base[view]
            mf = f"{r['fragments_per_second'] / 1e6:8.3f}" if "fragments_per_second" in r else f"{'':8s}"
            print(f"{label:14s} {r['renderer']:10s} {view:5s} {r['mode']:6s} {r['frames']:6d} {r['mean_ms']:9.2f} {r['median_ms']:9.2f} {r['min_ms']:9.2f} {r['max_ms']:9.2f} {mf} {r['ratio_to_glsl_shade']:6.2f}")
            rows.append(r)
        renderer.release()
    return rows


def _embree():
    """experiments/_embree.py of this checkout (Embree through the embreex wheel), or None."""
    import importlib
    import sys
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "experiments"
    if not (folder / "_embree.py").exists():
        return None
    sys.path.insert(0, str(folder))
    try:
        mod = importlib.import_module("_embree")
        mod._driver()  # compiles the C driver; fails without embreex or a C compiler
        return mod
    except Exception as exc:  # noqa: BLE001 - reported, the rest of the benchmark runs
        print(f"Embree: not available ({type(exc).__name__}: {exc}); pip install embreex (the 'bench' extra)")
        return None
    finally:
        sys.path.remove(str(folder))


#: `trace`'s BVH path as configured by default, and with packets, chunks in parallel and
#: chord capsules switched off (per-ray traversal, one chunk at a time, 16,384 rays a
#: chunk): the speed-up of each, measured in the same run.
TRACE_CONFIGS = {
    "jax-trace": {},
    "jax-trace-per-ray": {"PACKET_RAYS": 0, "RAY_CHUNK": 16384},
    "jax-trace-serial": {"PACKET_RAYS": 0, "RAY_CHUNK": 16384, "TRACE_WORKERS": 1, "CAPSULES": 0},
}


@contextlib.contextmanager
def _trace_config(cfg: dict):
    """Set `tubejax._trace`'s module settings for a block (benchmarks only)."""
    from . import _trace

    old = {k: getattr(_trace, k) for k in cfg}
    try:
        for k, v in cfg.items():
            setattr(_trace, k, v)
        yield
    finally:
        for k, v in old.items():
            setattr(_trace, k, v)


def bench_scale(sizes=(1_000, 10_000, 100_000), side: int = 512, frame_segments: int = 787_327, frame_size=(1920, 1080), repeat: int = 3, no_jax: bool = False, builders: bool = True, brute: bool = False, **_) -> list[dict]:
    """`tubejax.trace` (JAX, BVH), the compute-shader BVH frame (GLSL, `ComputeRenderer`) and
    Embree (ROUND_HERMITE curves, C driver on 2 threads, experiments/_embree.py) on the same
    scenes and rays, in one process: furball of each size in `sizes`, `side` x `side` orbit
    cameras far and close; then one `frame_size` frame of a `frame_segments` furball, far
    (0 skips it). Embree and the GLSL frame: best of `repeat`; JAX: one warm run. Prints
    rays/s, ratios to Embree, hit-mask agreement with Embree, BVH build seconds and memory
    (SAH and Morton builders; with `builders`, the GLSL frame through each). `brute`: also
    the brute force (`trace(accel="none")`) against the BVH on 16,384 rays spread over the
    image (the same compiled chunk shapes), with their ratio."""
    import os

    from . import datasets, orbit_camera, trace
    from ._bvh import build_bvh, piece_bounds
    from ._trace import tube_pieces
    from .gl import ComputeRenderer, default_context

    emb = _embree()
    ctx = default_context()
    print(f"GL: {ctx.info['GL_RENDERER']}; load average {os.getloadavg()[0]:.1f}; Embree: {'yes' if emb else 'no'}")
    rows = []
    hdr = f"{'segments':>9s} {'view':5s} {'path':14s} {'rays/s':>10s} {'ratio':>7s} {'hit=emb':>8s} {'build s':>8s} {'MiB':>6s}"
    print(hdr)

    def show(r):
        ratio = f"{r['ratio_to_embree']:7.3g}" if r.get("ratio_to_embree") is not None else f"{'':7s}"
        agree = f"{r['hit_agreement_embree']:8.5f}" if r.get("hit_agreement_embree") is not None else f"{'':8s}"
        build = f"{r['build_s']:8.3f}" if r.get("build_s") is not None else f"{'':8s}"
        mib = f"{r['bvh_mib']:6.1f}" if r.get("bvh_mib") is not None else f"{'':6s}"
        print(f"{r['segments']:9d} {r['view']:5s} {r['path']:14s} {r['rays_per_s']:10.4g} {ratio} {agree} {build} {mib}", flush=True)
        rows.append(r)

    jobs = [(n, (side, side), ("far", "close")) for n in sizes]
    if frame_segments:
        jobs.append((frame_segments, tuple(frame_size), ("far",)))
    for n, (w, h), views in jobs:
        tubes = datasets.furball(*((10_000, frame_segments) if n == frame_segments else (max(1, n // 100), n)), seed=0)
        pieces = tube_pieces(tubes)
        ctrl, crad = np.asarray(pieces.control), np.asarray(pieces.control_radius)
        bvhs = {}
        for b in ("sah", "morton") if builders else ("sah",):
            t0 = time.perf_counter()  # the host build: piece boxes + tree
            bvhs[b] = build_bvh(*piece_bounds(ctrl, crad), builder=b)
            bvhs[b, "s"] = time.perf_counter() - t0
        for view in views:
            cam = orbit_camera(tubes, view=view, width=w, height=h)
            o, d = cam.rays()
            base = dict(segments=tubes.num_segments, view=view, width=w, height=h, rays=len(o))
            ref = None
            if emb is not None:
                loops = [emb.trace_scene(tubes, o, d, near=cam.near) for _ in range(repeat + 1)][1:]  # first: warm-up
                ref = np.isfinite(loops[0]["distance"])
                e_rate = len(o) / min(x["seconds"] for x in loops)
                show({**base, "path": "embree", "rays_per_s": e_rate, "build_s": min(x["build_seconds"] for x in loops), "ratio_to_embree": 1.0})
            for b in [k for k in bvhs if isinstance(k, str)]:
                r = ComputeRenderer(tubes, ctx=ctx, accel=bvhs[b])
                try:
                    ms = r.time_frames([cam] * repeat)
                    img = r.render(cam)
                finally:
                    r.release()
                row = {**base, "path": f"glsl-frame-{b}", "rays_per_s": len(o) / ms.min(), "frame_ms": 1e3 * ms.min(), "build_s": bvhs[b, "s"], "bvh_mib": bvhs[b].nbytes / 2**20}
                if ref is not None:
                    row.update(ratio_to_embree=row["rays_per_s"] / e_rate, hit_agreement_embree=float(np.mean(img.hit.ravel() == ref)))
                show(row)
            if not no_jax and n != frame_segments:
                step = max(1, len(o) // 16384)  # compile on rays spread over the image (the same chunk shapes)
                for name, cfg in TRACE_CONFIGS.items():
                    with _trace_config(cfg):
                        trace(o[::step][:16384], d[::step][:16384], tubes, near=cam.near, accel=bvhs["sah"])
                best, stages = {}, {}
                for _ in range(max(1, repeat - 1)):  # interleaved, best of
                    for name, cfg in TRACE_CONFIGS.items():
                        st = {}
                        with _trace_config(cfg):
                            t0 = time.perf_counter()
                            res = trace(o, d, tubes, near=cam.near, accel=bvhs["sah"], stats=st)
                            sec = time.perf_counter() - t0
                        if sec < best.get(name, (np.inf,))[0]:
                            best[name], stages[name] = (sec, res), st
                for name in TRACE_CONFIGS:
                    sec, res = best[name]
                    st = stages[name]
                    row = {**base, "path": name, "rays_per_s": len(o) / sec, "seconds": sec, "build_s": bvhs["sah", "s"], "bvh_mib": bvhs["sah"].nbytes / 2**20, **st}
                    if name != "jax-trace":
                        row["speedup_of_default"] = sec / best["jax-trace"][0]
                        row["hits_equal_default"] = bool(np.array_equal(res.hit, best["jax-trace"][1].hit))
                    if ref is not None:
                        row.update(ratio_to_embree=row["rays_per_s"] / e_rate, hit_agreement_embree=float(np.mean(res.hit == ref)))
                    show(row)
                    print(f"{'':15s} {name} stages (summed over chunks in flight): traverse {st['traverse_s']:.2f} s, host step {st['sort_s']:.2f} s, kernel {st['kernel_s']:.2f} s; per ray {st['candidates'] / len(o):.2f} candidates, {st['taken'] / len(o):.2f} taken, {st['kernel_pairs'] / len(o):.2f} run by the kernel")
                res = best["jax-trace"][1]
                if brute:
                    so, sd = o[::step][:16384], d[::step][:16384]
                    trace(so[:1024], sd[:1024], tubes, near=cam.near, accel="none")  # compile
                    t0 = time.perf_counter()
                    slow = trace(so, sd, tubes, near=cam.near, accel="none")
                    t1 = time.perf_counter()
                    fast = trace(so, sd, tubes, near=cam.near, accel=bvhs["sah"])
                    t2 = time.perf_counter()
                    row = {**base, "rays": len(so), "path": "jax-brute", "rays_per_s": len(so) / (t1 - t0), "bvh_speedup": (t1 - t0) / (t2 - t1), "hit_agreement_bvh": float(np.mean(slow.hit == fast.hit))}
                    show(row)
                    print(f"{'':15s} brute force on {len(so)} of the rays: BVH {row['bvh_speedup']:.1f}x faster, hit masks equal on {row['hit_agreement_bvh']:.5f}")
    return rows


def _fit_row(r, seconds) -> dict:
    return {**r.row(), "seconds": seconds}


def fornix():
    """The fornix (300 streamlines, 14,576 points, DIPY's bundled `tracks300.trk`) as
    polylines, or None without dipy."""
    try:
        from dipy.data import get_fnames
    except ImportError:
        return None
    from .io import load_polylines

    return load_polylines(get_fnames(name="fornix"))


def fit_methods():
    """(label, function) of the fitter and every baseline, in table order (DIPY only when installed)."""
    from . import fit as F

    methods = [("fit", F.fit)]
    try:
        import dipy  # noqa: F401

        methods.append(("DIPY compress_streamlines", F.dipy_compress))
    except ImportError:
        pass
    return methods + [("scipy splprep", F.spline_fit), ("RDP + Catmull-Rom", F.catmull_rom_rdp), ("Catmull-Rom every m-th", F.catmull_rom_stride), ("Catmull-Rom all points", F.catmull_rom_all)]


def bench_fit_set(name: str, polylines, tol: float) -> dict:
    """Every method on one polyline set at `tol`, in this process: wall time (including each
    method's own measurement of its result), points per second, counts, errors, and the
    fitter's nodes over DIPY's points and over splprep's knots (a spline's knots: its
    segments plus one per tube)."""
    import warnings

    rows = {}
    for label, fn in fit_methods():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            r = fn(polylines, tol)
            sec = time.perf_counter() - t0
        own = r.info.get("dipy_seconds", r.seconds) if label != "fit" else sec
        rows[label] = {**_fit_row(r, sec), "own_seconds": own, "points_per_second": polylines.num_points / sec, "knots": r.num_segments + len(polylines)}
    fit = rows["fit"]
    out = dict(name=name, streamlines=len(polylines), points=polylines.num_points, tolerance=tol, rows=rows)
    if "DIPY compress_streamlines" in rows:
        out["nodes_over_dipy_points"] = fit["nodes"] / rows["DIPY compress_streamlines"]["nodes"]
    out["nodes_over_splprep_knots"] = fit["nodes"] / rows["scipy splprep"]["knots"]
    print(f"{name}: {len(polylines)} streamlines, {polylines.num_points} points, tolerance {tol} (distance to the centre curve and radius error per point)")
    print(f"{'method':28s} {'seconds':>8s} {'own s':>8s} {'points/s':>9s} {'nodes':>7s} {'segments':>8s} {'max dist':>9s} {'rms dist':>9s} {'above':>6s}")
    for k, r in rows.items():
        print(f"{k:28s} {r['seconds']:8.3f} {r['own_seconds']:8.3f} {r['points_per_second']:9.3g} {r['nodes']:7d} {r['segments']:8d} {r['max_distance']:9.4g} {r['rms_distance']:9.4g} {r['points_above']:6d}")
    print("  (seconds: the call, with its measurement of the result; own s: the method alone, for the fitter everything)")
    ratios = [f"fit nodes / splprep knots {out['nodes_over_splprep_knots']:.3f}"]
    if "nodes_over_dipy_points" in out:
        ratios.insert(0, f"fit nodes / DIPY points {out['nodes_over_dipy_points']:.3f} ({1 / out['nodes_over_dipy_points']:.2f}x fewer)")
    print("  " + "; ".join(ratios))
    return out


def bench_fit(n: int = 15_000, tol: float = 0.25, seed: int = 0, **_) -> dict:
    """Fitting at an absolute tolerance `tol` (mm), every method in one process, each result
    measured by the same `tubejax.fit.measure` definitions: the fornix (DIPY's bundled
    streamlines; without dipy the tractography-like set of `tubejax.flows`) and a synthetic
    tractogram of about `n` points (`flows.tractogram_chunk`: 30-90 mm streamlines, 2 mm steps)."""
    from . import flows

    sets = {}
    fx = fornix()
    sets["fornix" if fx is not None else "tractography-like (flows)"] = fx if fx is not None else flows.tractography(seed=seed)
    sets["synthetic tractogram"] = flows.tractogram_chunk(0, max(2, n // 32), seed=seed)
    return {name: bench_fit_set(name, pl, tol) for name, pl in sets.items()}


def bench_grad(n: int = 100_000, segments: int = 10_000, methods=("cubic",), repeat: int = 3, **_) -> list[dict]:
    """Gradient / forward time of `tubejax.trace`: `n` camera rays (float32, the paper's close
    view, about 60% hitting) against a furball of `segments` segments (10 per tube). Forward:
    the host `trace` (through its BVH). Gradient: `eqx.filter_grad` of a loss of every output
    (distance, t, normal, colour) with respect to the whole `Tubes` and the rays, run eagerly
    (the host `trace` chooses, then the re-evaluation and its reverse pass) and under
    `eqx.filter_jit` (the in-program brute-force search chooses). Compiled first, then timed
    alternately, best of `repeat`; ratio = gradient / forward."""
    import equinox as eqx
    import jax.numpy as jnp

    from . import datasets, orbit_camera, trace

    tubes = datasets.furball(n_tubes=max(1, segments // 10), n_segments=segments, seed=0)
    side = int(np.ceil(np.sqrt(n)))
    o, d = orbit_camera(tubes, width=side, height=side, view="close").rays()
    o, d = jnp.asarray(o[:n]), jnp.asarray(d[:n])
    rows = []
    print(f"grad: {n} rays, furball of {tubes.num_segments} segments, float32, best of {repeat} alternating runs")
    print(f"{'method':10s} {'forward s':>10s} {'grad s':>8s} {'ratio':>6s} {'jit grad s':>11s} {'ratio':>6s} {'hit':>6s}")
    for method in methods:

        def loss(args, method=method):
            tb, oo, dd = args
            r = trace(oo, dd, tb, method=method)
            return jnp.sum(jnp.where(r.hit, r.distance, 0.0)) + jnp.sum(r.t) + jnp.sum(r.normal) + jnp.sum(r.color)

        runs = {"forward": lambda method=method: trace(o, d, tubes, method=method).distance, "grad": lambda: eqx.filter_grad(loss)((tubes, o, d))[0].position}
        jit_grad = eqx.filter_jit(eqx.filter_grad(loss))
        runs["jit"] = lambda: jit_grad((tubes, o, d))[0].position
        for fn in runs.values():  # compile
            jnp.asarray(fn()).block_until_ready()
        best = dict.fromkeys(runs, np.inf)
        for _ in range(repeat):
            for key, fn in runs.items():
                t0 = time.perf_counter()
                jnp.asarray(fn()).block_until_ready()
                best[key] = min(best[key], time.perf_counter() - t0)
        hit = float(np.mean(trace(o, d, tubes, method=method).hit))
        fwd = best["forward"]
        row = {"method": method, "rays": n, "segments": tubes.num_segments, "forward_s": fwd, "gradient_s": best["grad"], "ratio": best["grad"] / fwd, "jit_gradient_s": best["jit"], "jit_ratio": best["jit"] / fwd, "hit_fraction": hit}
        print(f"{method:10s} {fwd:10.3f} {best['grad']:8.3f} {row['ratio']:6.2f} {best['jit']:11.3f} {row['jit_ratio']:6.2f} {hit:6.2f}")
        rows.append(row)
    return rows


def bench_render_paper(quick: bool = False, frames: int | None = None) -> int:
    """`render --protocol paper`: the paper's benchmark, `experiments/render_bench.py` of the
    source checkout (it needs the experiments' Embree driver and tessellation baseline)."""
    import runpy
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "experiments" / "render_bench.py"
    if not script.is_file():
        print(f"error: --protocol paper runs experiments/render_bench.py of a source checkout; not found at {script}", file=sys.stderr)
        return 1
    argv = [str(script), *(["--quick"] if quick else []), *(["--frames", str(frames)] if frames else [])]
    old, sys.argv = sys.argv, argv
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = old
    return 0


@dataclass(frozen=True)
class Benchmark:
    """A benchmark of `tubejax bench NAME`: the function and the command-line options it
    takes, as {option dest: keyword of `fn`} (the options are declared once, in
    `tubejax/commands/bench.py`)."""

    fn: Callable
    options: dict


#: `tubejax bench NAME` (and `python -m tubejax.bench NAME`); a new benchmark is one line here.
BENCHES = {
    "intersect": Benchmark(bench_intersect, {"pairs": "n"}),
    "trace": Benchmark(bench_trace, {"rays": "n", "segments": "segments"}),
    "render": Benchmark(bench_render, {"rays": "n", "segments": "segments", "frames": "frames", "jax_frames": "jax_frames", "method": "methods", "adaptive": "adaptive", "protocol": "protocol", "quick": "quick"}),
    "fit": Benchmark(bench_fit, {"points": "n", "tol": "tol"}),
    "scale": Benchmark(bench_scale, {"sizes": "sizes", "frame_segments": "frame_segments", "no_jax": "no_jax", "brute": "brute"}),
    "grad": Benchmark(bench_grad, {"rays": "n", "segments": "segments", "method": "methods"}),
}


def main(argv=None) -> int:
    """`python -m tubejax.bench NAME [options]`: the same command line as `tubejax bench`."""
    from .cli import main as cli_main

    return cli_main(["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
