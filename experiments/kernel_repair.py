"""What the closed-closed repair of `interval_minimum` changes: wrong hits before and after.

Quadratic kernel (`tubejax.intersect`): on the study's risk distributions (axial rays, ray
origins inside, HotRoom-like, strongly varying radius: where the study's kernel misses came
from), the cases of the study run's first chunks (same keys, so the same cases), every case is compared with the study's dense float64
reference (`tubejax.study._stages.kernel_check`: `reference_case`, 1,025 samples per g > 0
interval + golden section) for the kernel ("kernel", with the repair) and the paper's
per-interval minimum alone ("paper", `paper_minimum`, same floor of g), at the settings of
`_stages.KERNEL_CHECKS` (10 halvings float64 / float32, 40 float64).

Cubic method (`tubejax.methods.cubic`, no dense JAX reference of its own): the same cases
as cubic Bezier segments (degree-elevated, and with the inner control points perturbed so
the curve is truly cubic); "paper" is `_poly` with `paper_minimum` in place of
`interval_minimum`. Cases where the two answers differ by more than the tolerance are checked
against `tubejax.reference` (float64 brute force): which one is right.

    python experiments/kernel_repair.py [--quick] [--chunks K] [--cubic-cases N] [--parts quadratic,cubic,cost]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

DISTRIBUTIONS = ("axial", "inside", "hotroom", "varying_radius")
OUT = Path(__file__).resolve().parent / "out" / "kernel_repair.json"


def study_chunks(dist, chunks, seed):
    """The cases of the study run's first `chunks` chunks of `dist` (`tubejax study roots`
    with its default distributions and chunk size: chunk i draws from distribution i % D with
    key fold_in(key(seed), i)), so a case here is the study's case of the same index."""
    from tubejax.study import sample
    from tubejax.study._cases import Cases
    from tubejax.study._distributions import DISTRIBUTIONS as ALL
    from tubejax.study import StudyConfig

    chunk, order = StudyConfig().chunk, tuple(ALL)
    parts = [sample(dist, jax.random.fold_in(jax.random.key(seed), order.index(dist) + len(order) * k), chunk) for k in range(chunks)]
    return Cases(*(np.concatenate([np.asarray(getattr(p, f)) for p in parts]) for f in ("origin", "direction", "control", "control_radius"))), chunk


def quadratic(dist, chunks, seed, examples=10):
    from tubejax.study._stages import KERNEL_CHECKS, kernel_check

    cases, chunk = study_chunks(dist, chunks, seed)
    n = len(cases.origin)
    t0 = time.perf_counter()
    errs = kernel_check(cases, np.arange(n))
    out = {"cases": n, "study_chunks": chunks, "seconds": time.perf_counter() - t0}
    for label, _, tol, _ in KERNEL_CHECKS:
        for name in ("paper", "kernel"):
            e = errs[(name, label)]
            wrong = np.flatnonzero(e > tol)
            out[f"{name}_{label}"] = {
                "tolerance": tol,
                "wrong_hits": len(wrong),
                "hit_miss_disagreements": int(np.sum(np.isinf(e))),
                "examples": [{"chunk_case": int(i % chunk), "chunk_k": int(i // chunk), "error": float(e[i])} for i in wrong[:examples]],
            }
    return out


def elevate(b):
    return np.stack([b[:, 0], (b[:, 0] + 2 * b[:, 1]) / 3, (2 * b[:, 1] + b[:, 2]) / 3, b[:, 2]], 1)


_CUBIC = {}


def cubic_run(paper, dtype, iterations, args):
    """Cubic method (jitted once per setting); `paper`: `paper_minimum` in place of
    `interval_minimum` in `_poly` while it is traced."""
    from tubejax import _intersect as K
    from tubejax.methods import _poly, cubic

    key = (paper, np.dtype(dtype).name, iterations)
    if key not in _CUBIC:
        _CUBIC[key] = jax.jit(jax.vmap(lambda *x: cubic.intersect(*x, iterations=iterations)))
    orig = _poly.interval_minimum
    if paper:

        def paper_only(h, g, a, b, a_open, b_open, iterations, hsign=1.0, root=K.bisect):
            return K.paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign, derivative=_poly.f_derivative, root=root)

        _poly.interval_minimum = paper_only
    try:
        h = _CUBIC[key](*(jnp.asarray(x, dtype) for x in args))
        return np.asarray(h.hit), np.asarray(h.distance, np.float64)
    finally:
        _poly.interval_minimum = orig


def cubic_cases(dist, n, seed, kind):
    from tubejax.study import sample

    cs = sample(dist, jax.random.key(seed + 1), n)
    q, qr = np.asarray(cs.control), np.asarray(cs.control_radius)
    c, r = elevate(q), elevate(qr[..., None])[..., 0]
    size = np.linalg.norm(q[:, 2] - q[:, 0], axis=1) + np.abs(qr).max(1)
    if kind == "perturbed":
        rng = np.random.default_rng(seed)
        c, r = c.copy(), r.copy()
        c[:, 1:3] += rng.normal(0, 0.15, (n, 2, 3)) * size[:, None, None]
        r[:, 1:3] *= rng.uniform(0.7, 1.3, (n, 2))
    return (np.asarray(cs.origin), np.asarray(cs.direction), c, r), size


def cubic(dist, n, seed, kind, check_max=200):
    from tubejax import reference

    args, size = cubic_cases(dist, n, seed, kind)
    o, d, c, r = args
    out = {"cases": n}
    for dtype, it, tol in ((jnp.float64, 40, 1e-6), (jnp.float64, 8, 1e-3), (jnp.float32, 8, 1e-3)):
        label = f"{np.dtype(dtype).name}_iterations_{it}"
        ph, pd = cubic_run(True, dtype, it, args)
        kh, kd = cubic_run(False, dtype, it, args)
        diff = np.where(ph & kh, np.abs(pd - kd) / size, np.where(ph == kh, 0.0, np.inf))
        ids = np.flatnonzero(diff > tol)
        row = {"tolerance": tol, "differ": len(ids)}
        chk = ids[:check_max]
        if len(chk):
            seg = reference.Segments(c[chk, 0], 3 * (c[chk, 1] - c[chk, 0]), c[chk, 3], 3 * (c[chk, 3] - c[chk, 2]), r[chk, 0], 3 * (r[chk, 1] - r[chk, 0]), r[chk, 3], 3 * (r[chk, 3] - r[chk, 2]))
            ref = reference.intersect_pairs(o[chk], d[chk], seg, samples=4097)
            err = lambda hh, dd: np.where(hh & ref["hit"], np.abs(dd - ref["distance"]) / size[chk], np.where(hh == ref["hit"], 0.0, np.inf))  # noqa: E731
            row |= {"checked": len(chk), "paper_wrong": int(np.sum(err(ph[chk], pd[chk]) > tol)), "kernel_wrong": int(np.sum(err(kh[chk], kd[chk]) > tol))}
        out[label] = row
    return out


def _paper_patch(module, name):
    """Context: `module.name` (an `interval_minimum`) replaced by the paper's scheme alone."""
    import contextlib

    from tubejax import _intersect as K

    @contextlib.contextmanager
    def ctx():
        orig = getattr(module, name)

        def paper_only(h, g, a, b, a_open, b_open, iterations, hsign=1.0, root=K.bisect, **kw):
            if module is K:
                return K.paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign, **kw)
            return K.paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign, derivative=module.f_derivative, root=root)

        setattr(module, name, paper_only)
        try:
            yield
        finally:
            setattr(module, name, orig)

    return ctx()


def cost(pairs, repeat=7):
    """Tests/s of the kernel and of the paper's scheme alone, compiled in this process and
    timed alternately (best of `repeat`), on `tubejax.bench.random_pairs` (quadratic pieces)
    and the same pieces degree-elevated for `cubic`, float32 and float64."""
    import contextlib

    from tubejax import _intersect as K
    from tubejax.bench import random_pairs
    from tubejax.methods import _poly, cubic as cubic_method

    rows = []
    for method, it in (("bisection", 10), ("cubic", 8)):
        for dtype in (np.float32, np.float64):
            o, d, c, r = random_pairs(pairs, dtype=np.float64)
            if method == "cubic":
                c, r = elevate(c), elevate(r[..., None])[..., 0]
            args = tuple(jnp.asarray(x, dtype) for x in (o, d, c, r))
            fn = K.intersect if method == "bisection" else cubic_method.intersect
            fns = {}
            for variant in ("paper", "kernel"):
                patch = (_paper_patch(K, "interval_minimum") if method == "bisection" else _paper_patch(_poly, "interval_minimum")) if variant == "paper" else contextlib.nullcontext()
                f = jax.jit(jax.vmap(lambda *x, fn=fn: fn(*x, iterations=it)))
                with patch:
                    f(*args).distance.block_until_ready()  # traced and compiled under the patch
                fns[variant] = f
            best = {v: np.inf for v in fns}
            for _ in range(repeat):
                for v, f in fns.items():
                    t0 = time.perf_counter()
                    f(*args).distance.block_until_ready()
                    best[v] = min(best[v], time.perf_counter() - t0)
            row = {"method": method, "dtype": np.dtype(dtype).name, "iterations": it, "pairs": pairs}
            row |= {f"{v}_tests_per_second": pairs / best[v] for v in best}
            row["kernel_over_paper"] = best["paper"] / best["kernel"]
            rows.append(row)
            print("cost", json.dumps(row), flush=True)
    return rows


def main(*, seed: int = 0, quick: bool = False, chunks: int = 3, cubic_cases_n: int = 20_000, parts=("quadratic", "cubic"), out: Path = OUT) -> dict:
    """Quadratic: the study's first `chunks` chunks (65,536 cases each) of every distribution;
    cubic: `cubic_cases_n` cases per distribution and kind (quick: 1 chunk, 1,024)."""
    k, m = (1, 1024) if quick else (chunks, cubic_cases_n)
    res = {"config": {"seed": seed, "quick": quick, "quadratic_study_chunks": k, "cubic_cases": m, "distributions": DISTRIBUTIONS, "parts": list(parts)}}
    try:
        res["git"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        res["git"] = None
    res["versions"] = {"python": sys.version.split()[0], "jax": jax.__version__, "numpy": np.__version__}
    res["quadratic"], res["cubic"] = {}, {}
    if "cost" in parts:
        res["cost"] = cost(20_000 if quick else 100_000)
    for dist in DISTRIBUTIONS if "quadratic" in parts else ():
        res["quadratic"][dist] = quadratic(dist, k, seed)
        print("quadratic", dist, json.dumps(res["quadratic"][dist]), flush=True)
    for dist in DISTRIBUTIONS if "cubic" in parts else ():
        for kind in ("elevated", "perturbed"):
            res["cubic"][f"{dist}_{kind}"] = cubic(dist, m, seed, kind)
            print("cubic", dist, kind, json.dumps(res["cubic"][f"{dist}_{kind}"]), flush=True)
    from tubejax.io import atomic_write

    with atomic_write(out, "w") as fh:
        json.dump(res, fh, indent=1)
    return res


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--chunks", type=int, default=3, help="quadratic: study chunks (65,536 cases) per distribution")
    p.add_argument("--cubic-cases", type=int, default=20_000, help="cubic cases per distribution and kind")
    p.add_argument("--parts", default="quadratic,cubic", help="comma-separated: quadratic, cubic, cost")
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args()
    main(seed=a.seed, quick=a.quick, chunks=a.chunks, cubic_cases_n=a.cubic_cases, parts=tuple(a.parts.split(",")), out=a.out)
