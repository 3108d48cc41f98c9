"""Benchmarks that print figures (never assert times): `python -m tubejax.bench intersect`.

`fit`: fitting a tractography-sized polyline set (300 streamlines, 15,000 points) under a
tolerance: time, node counts and errors of the fitter (cold and warm) and each baseline.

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
        with jax.experimental.enable_x64(dtype == np.float64):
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


def _fit_row(r, seconds) -> dict:
    return dict(
        method=r.method,
        seconds=seconds,
        nodes=r.num_nodes,
        segments=r.num_segments,
        input_points=r.input_points,
        max_distance=r.max_distance,
        rms_distance=r.rms_distance,
        max_radius_error=r.max_radius_error,
        points_above=r.points_above,
    )


def bench_fit(n: int = 15_000, tol: float = 0.25, seed: int = 0) -> dict:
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


BENCHES = {"intersect": bench_intersect, "fit": bench_fit}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tubejax.bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=sorted(BENCHES))
    p.add_argument("--pairs", type=int, default=None, help="problem size (default: the benchmark's own)")
    args = p.parse_args(argv)
    import jax

    print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({jax.device_count()} device(s))")
    BENCHES[args.name](**({} if args.pairs is None else {"n": args.pairs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
