"""What the closed-closed repair of `interval_minimum` changes: wrong hits before and after.

Quadratic kernel (`tubejax.intersect`): on the study's risk distributions (axial rays, ray
origins inside, HotRoom-like), every case is compared with the study's dense float64
reference (`tubejax.study._runner.kernel_check`: `reference_case`, 1,025 samples per g > 0
interval + golden section) for the kernel ("kernel", with the repair) and the paper's
per-interval minimum alone ("paper", `paper_minimum`, same floor of g), at the settings of
`_runner.KERNEL_CHECKS` (10 halvings float64 / float32, 40 float64).

Cubic method (`tubejax.methods.cubic`, no dense JAX reference of its own): the same cases
as cubic Bezier segments (degree-elevated, and with the inner control points perturbed so
the curve is truly cubic); "paper" is `_poly` with `paper_minimum` in place of
`interval_minimum`. Cases where the two answers differ by more than the tolerance are checked
against `tubejax.reference` (float64 brute force): which one is right.

    python experiments/kernel_repair.py [--quick] [--cases N] [--cubic-cases N]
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

DISTRIBUTIONS = ("axial", "inside", "hotroom")
OUT = Path(__file__).resolve().parent / "out" / "kernel_repair.json"


def quadratic(dist, n, seed):
    from tubejax.study import sample
    from tubejax.study._runner import KERNEL_CHECKS, kernel_check

    cases = sample(dist, jax.random.key(seed), n)
    t0 = time.perf_counter()
    errs = kernel_check(cases, np.arange(n))
    out = {"cases": n, "seconds": time.perf_counter() - t0}
    for label, _, tol, _ in KERNEL_CHECKS:
        for name in ("paper", "kernel"):
            e = errs[(name, label)]
            out[f"{name}_{label}"] = {"tolerance": tol, "wrong_hits": int(np.sum(e > tol)), "hit_miss_disagreements": int(np.sum(np.isinf(e)))}
    return out


def elevate(b):
    return np.stack([b[:, 0], (b[:, 0] + 2 * b[:, 1]) / 3, (2 * b[:, 1] + b[:, 2]) / 3, b[:, 2]], 1)


def cubic_run(paper, dtype, iterations, args):
    from tubejax import _intersect as K
    from tubejax.methods import _poly, cubic

    orig = _poly.interval_minimum
    if paper:

        def paper_only(h, g, a, b, a_open, b_open, iterations, hsign=1.0, root=K.bisect):
            return K.paper_minimum(h, g, a, b, a_open, b_open, iterations, hsign, derivative=_poly.f_derivative, root=root)

        _poly.interval_minimum = paper_only
    try:
        f = jax.jit(jax.vmap(lambda *x: cubic.intersect(*x, iterations=iterations)))
        h = f(*(jnp.asarray(x, dtype) for x in args))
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


def main(*, seed: int = 0, quick: bool = False, cases: int = 200_000, cubic_cases_n: int = 20_000, out: Path = OUT) -> dict:
    n, m = (4096, 1024) if quick else (cases, cubic_cases_n)
    res = {"config": {"seed": seed, "quick": quick, "quadratic_cases": n, "cubic_cases": m, "distributions": DISTRIBUTIONS}}
    try:
        res["git"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        res["git"] = None
    res["versions"] = {"python": sys.version.split()[0], "jax": jax.__version__, "numpy": np.__version__}
    res["quadratic"], res["cubic"] = {}, {}
    for dist in DISTRIBUTIONS:
        res["quadratic"][dist] = quadratic(dist, n, seed)
        print("quadratic", dist, json.dumps(res["quadratic"][dist]), flush=True)
    for dist in DISTRIBUTIONS:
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
    p.add_argument("--cases", type=int, default=200_000, help="quadratic cases per distribution")
    p.add_argument("--cubic-cases", type=int, default=20_000, help="cubic cases per distribution and kind")
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args()
    main(seed=a.seed, quick=a.quick, cases=a.cases, cubic_cases_n=a.cubic_cases, out=a.out)
