"""Benchmarks that print figures (never assert times): `python -m tubejax.bench intersect`.

`fit`: fitting a tractography-sized polyline set (300 streamlines, 15,000 points) under a
tolerance: time, node counts and errors of the fitter (cold and warm) and each baseline.

`grad`: gradient / forward time of `tubejax.trace` (`bench_grad`).

`intersect`: ray / sub-segment tests per second of the JAX kernel on random pairs (rays
aimed near random curved sub-segments, about half of them hitting), for float32 and
float64 and a few iteration counts; the ratio is against float32 at the default count,
run in the same process.
"""

from __future__ import annotations

import argparse
import time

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
    res = trace(o[:4096], d[:4096], tubes)  # compile once (same chunk shapes)
    t1 = time.perf_counter()
    res = trace(o, d, tubes, progress=True)
    t2 = time.perf_counter()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    row = {"rays": n, "segments": tubes.num_segments, "compile_and_first_chunk_s": t1 - t0, "seconds": t2 - t1, "rays_per_second": n / (t2 - t1), "hit_fraction": float(res.hit.mean()), "peak_rss_mib": rss}
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
    return row


def bench_render(n: int = 100_000, segments: int = 10_000, frames: int = 8, jax_frames: int = 2, methods=("bisection",), adaptive=None, **_) -> list[dict]:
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
    (named `<method>+adaptive(<f>px)`).
    """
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


def _fit_row(r, seconds) -> dict:
    return {**r.row(), "seconds": seconds}


def bench_fit(n: int = 15_000, tol: float = 0.25, seed: int = 0, **_) -> dict:
    """Fitting a tractography-like set (`n // 50` streamlines, `n` points, `tubejax.flows`) under
    an absolute tolerance `tol` (mm): the fitter cold (with compilation, unless the persistent
    cache holds the kernels) and warm, and every baseline, in one process; ratio = time over the
    warm fit's."""
    from . import fit as F
    from .flows import tractography

    pl = tractography(max(1, n // 50), n, seed=seed)
    rows = {}
    for label in ("fit (cold)", "fit (warm)"):
        t0 = time.perf_counter()
        r = F.fit(pl, tol)
        rows[label] = _fit_row(r, time.perf_counter() - t0)
    for fn in (F.catmull_rom_all, F.catmull_rom_rdp, F.spline_fit, F.catmull_rom_stride):
        t0 = time.perf_counter()
        r = fn(pl, tol)
        rows[r.method] = _fit_row(r, time.perf_counter() - t0)
    warm = rows["fit (warm)"]["seconds"]
    print(f"fit: {len(pl)} streamlines, {pl.num_points} points, tolerance {tol} (distance to the centre curve and radius error per point)")
    print(f"{'method':32s} {'seconds':>8s} {'ratio':>6s} {'nodes':>7s} {'segments':>8s} {'max dist':>9s} {'rms dist':>9s} {'above':>6s}")
    for k, r in rows.items():
        r["ratio_to_fit_warm"] = r["seconds"] / warm
        print(f"{k:32s} {r['seconds']:8.2f} {r['ratio_to_fit_warm']:6.2f} {r['nodes']:7d} {r['segments']:8d} {r['max_distance']:9.4g} {r['rms_distance']:9.4g} {r['points_above']:6d}")
    return rows


def bench_grad(n: int = 100_000, segments: int = 10_000, methods=("cubic",), repeat: int = 3, **_) -> list[dict]:
    """Gradient / forward time of `tubejax.trace`: `n` camera rays (float32, the paper's close
    view, about 60% hitting) against a furball of `segments` segments (10 per tube). Forward: the host `trace`. Gradient: `eqx.filter_jit` of
    `eqx.filter_grad` of a loss of every output (distance, t, normal, colour) with respect to
    the whole `Tubes` and the rays (the same search inside, then the re-evaluation and its
    reverse pass). Compiled first, then timed alternately, best of `repeat`."""
    import equinox as eqx
    import jax.numpy as jnp

    from . import datasets, orbit_camera, trace

    tubes = datasets.furball(n_tubes=max(1, segments // 10), n_segments=segments, seed=0)
    side = int(np.ceil(np.sqrt(n)))
    o, d = orbit_camera(tubes, width=side, height=side, view="close").rays()
    o, d = jnp.asarray(o[:n]), jnp.asarray(d[:n])
    rows = []
    print(f"grad: {n} rays, furball of {tubes.num_segments} segments, float32, best of {repeat} alternating runs")
    print(f"{'method':10s} {'forward s':>10s} {'gradient s':>11s} {'ratio':>6s} {'hit':>6s}")
    for method in methods:
        def loss(args, method=method):
            tb, oo, dd = args
            r = trace(oo, dd, tb, method=method)
            return jnp.sum(jnp.where(r.hit, r.distance, 0.0)) + jnp.sum(r.t) + jnp.sum(r.normal) + jnp.sum(r.color)

        grad = eqx.filter_jit(eqx.filter_grad(loss))
        jax_block = lambda x: jnp.asarray(x.position).block_until_ready()  # noqa: E731
        res = trace(o, d, tubes, method=method)
        jax_block(grad((tubes, o, d))[0])
        fwd, bwd = np.inf, np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            trace(o, d, tubes, method=method)
            t1 = time.perf_counter()
            jax_block(grad((tubes, o, d))[0])
            t2 = time.perf_counter()
            fwd, bwd = min(fwd, t1 - t0), min(bwd, t2 - t1)
        row = {"method": method, "rays": n, "segments": tubes.num_segments, "forward_s": fwd, "gradient_s": bwd, "ratio": bwd / fwd, "hit_fraction": float(np.mean(res.hit))}
        print(f"{method:10s} {fwd:10.3f} {bwd:11.3f} {row['ratio']:6.2f} {row['hit_fraction']:6.2f}")
        rows.append(row)
    return rows


BENCHES = {"intersect": bench_intersect, "trace": bench_trace, "render": bench_render, "fit": bench_fit, "grad": bench_grad}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tubejax.bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=sorted(BENCHES))
    p.add_argument("--pairs", type=int, default=200_000, help="intersect: (ray, sub-segment) pairs")
    p.add_argument("--points", type=int, default=15_000, help="fit: polyline points (50 per streamline)")
    p.add_argument("--tol", type=float, default=0.25, help="fit: absolute tolerance")
    p.add_argument("--rays", type=int, default=100_000, help="trace: rays; render: pixels per frame")
    p.add_argument("--segments", type=int, default=10_000, help="trace, render: segments")
    p.add_argument("--frames", type=int, default=8, help="render: frames per orbit")
    p.add_argument("--jax-frames", type=int, default=2, help="render: frames per view for the JAX reference (0: skip)")
    p.add_argument("--method", default="bisection,cubic", help="render: comma-separated methods, the first is the ratio's baseline (default: %(default)s)")
    p.add_argument("--adaptive", type=float, default=None, metavar="FRACTION", help="render: also time each halving method with the adaptive count (pixel fraction)")
    args = p.parse_args(argv)
    methods = tuple(m.strip() for m in args.method.split(",") if m.strip())
    if args.name == "render":
        from .methods import glsl_method_defines

        for m in methods:
            glsl_method_defines(m)  # ValueError naming the GLSL methods
    import jax

    print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({jax.device_count()} device(s))")
    BENCHES[args.name](n=args.pairs) if args.name == "intersect" else BENCHES[args.name](n=args.points, tol=args.tol) if args.name == "fit" else BENCHES[args.name](n=args.rays, segments=args.segments, frames=args.frames, jax_frames=args.jax_frames, methods=methods, adaptive=args.adaptive)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
