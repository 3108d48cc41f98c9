"""The guaranteed kernel against the kernel before it: wrong hits and cost, in one process.

Three kernels, all compiled here:
- "before": the kernel as it was at `--before` (default 7bd81e3: the paper's scheme plus 9
  samples of f' on intervals closed at both ends, one-interval exit for rays starting
  inside), restored from git into a temporary package (`git show REV:tubejax/...`), so it
  is importable here only;
- "paper": today's pipeline with the paper's per-interval minimum
  (`tubejax.kernel.intersect(..., extremes=paper_extremes)`);
- "kernel": today's `tubejax.intersect` (`chord_extremes`: candidates from every root of P1).

Cases and references:
- the study run's first `--chunks` chunks (65,536 cases each) of its risk distributions
  (axial rays, origins inside, HotRoom-like, strongly varying radius), the same cases as the
  run's chunks, against the study's dense float64 reference (`tubejax.study.reference_case`:
  1,025 samples per g > 0 interval + golden section; the exit of the union of the chords for
  a ray starting inside), at 40 halvings in float64 (tolerance 1e-6 of the ray-space
  scale) and the method's default in float32 (10, 8 for cubic; tolerance 1e-3), float32
  wrong hits also counted outside the grazing band (`grazing_band`);
- every case file in tests/data against `tubejax.reference` (independent float64 brute force),
  the same settings;
- cubic (`--parts cubic`): the same distributions as truly cubic segments (degree-elevated,
  inner controls perturbed), `cubic` method before / kernel / paper; where they differ the
  cases are checked against `tubejax.reference`;
- cost (`--parts cost`): tests/s of each kernel on `tubejax.bench.random_pairs` (quadratic
  pieces at 10 halvings, the same pieces degree-elevated for cubic at 8), float32 and
  float64, compiled here and timed alternately (best of `repeat`).

- adversarial (`--parts adversarial`): every case of `tubejax.study.adversarial_search`
  (optimised cases that maximise the claims' root counts, and their perturbed probes), against
  the dense reference, the same settings.

    python experiments/kernel_repair.py [--quick] [--chunks K] [--parts cost,files,quadratic,adversarial,cubic]
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
DATA = HERE.parent / "tests" / "data"

from _docs import block, count, load_range, table  # noqa: E402

DISTRIBUTIONS = ("axial", "inside", "hotroom", "varying_radius")
OUT = HERE / "out" / "kernel_repair.json"
BEFORE = "7bd81e3"
#: (label, dtype, halvings, tolerance relative to the piece's scale): the acceptance settings;
#: halvings None: the method's default (10 for quadratic pieces, `CUBIC_ITERATIONS` = 8 for cubic).
SETTINGS = (("float64_iterations_40", jnp.float64, 40, 1e-6), ("float32_default_iterations", jnp.float32, None, 1e-3))


def halvings(it, cubic):
    from tubejax.constants import CUBIC_ITERATIONS, ITERATIONS

    return it if it is not None else (CUBIC_ITERATIONS if cubic else ITERATIONS)
KERNELS = ("before", "paper", "kernel")
PARTS = ("cost", "files", "quadratic", "adversarial", "cubic")


@functools.cache
def before_package(rev: str = BEFORE):
    """The kernel at `rev` as a temporary package `tubejax_before` (its `_intersect` and
    `methods.cubic` with what they import), for this comparison only."""
    root = Path(tempfile.mkdtemp(prefix="kernel_before_"))
    pkg = root / "tubejax_before"
    for name in ("__init__.py", "methods/__init__.py"):
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text("")
    for name in ("_constants.py", "_intersect.py", "methods/_poly.py", "methods/cubic.py"):
        text = subprocess.run(["git", "show", f"{rev}:tubejax/{name}"], cwd=HERE, capture_output=True, text=True, check=True).stdout
        (pkg / name).write_text(text)
    sys.path.insert(0, str(root))
    return importlib.import_module("tubejax_before._intersect"), importlib.import_module("tubejax_before.methods.cubic")


def kernel_fn(name: str, cubic: bool):
    """`intersect(o, d, c, r, *, iterations)` of kernel `name` for quadratic or cubic pieces."""
    from tubejax.kernel import intersect, paper_extremes

    if name == "before":
        quad, cub = before_package()
        return cub.intersect if cubic else quad.intersect
    if name == "paper":
        return functools.partial(intersect, extremes=paper_extremes)
    return intersect


_JIT: dict = {}


def run(name, cubic, dtype, iterations, args):
    """Hit and distance (float64) of kernel `name` on the cases `args` (one compile per setting)."""
    key = (name, cubic, np.dtype(dtype).name, iterations, args[0].shape[0])
    if key not in _JIT:
        fn = kernel_fn(name, cubic)
        _JIT[key] = jax.jit(jax.vmap(lambda *x: fn(*x, iterations=iterations)))
    h = _JIT[key](*(jnp.asarray(x, dtype) for x in args))
    return np.asarray(h.hit), np.asarray(h.distance, np.float64)


def relative_errors(hit, dist, ref_hit, ref_dist, scale):
    """|distance error| / scale, inf where hit and miss disagree."""
    return np.where(hit & ref_hit, np.abs(dist - ref_dist) / scale, np.where(hit == ref_hit, 0.0, np.inf))


def elevate(b):
    """Quadratic Bezier controls `(P, 3, ...)` -> the same curve as a cubic `(P, 4, ...)`."""
    return np.stack([b[:, 0], (b[:, 0] + 2 * b[:, 1]) / 3, (2 * b[:, 1] + b[:, 2]) / 3, b[:, 2]], 1)


def study_chunks(dist, chunks, seed):
    """The cases of the study run's first `chunks` chunks of `dist` (`tubejax study roots`
    with its default distributions and chunk size: chunk i draws from distribution i % D with
    key fold_in(key(seed), i)), so a case here is the study's case of the same index."""
    from tubejax.study import DISTRIBUTIONS as ALL, StudyConfig, sample

    chunk, order = StudyConfig().chunk, tuple(ALL)
    parts = [sample(dist, jax.random.fold_in(jax.random.key(seed), order.index(dist) + len(order) * k), chunk) for k in range(chunks)]
    return [np.concatenate([np.asarray(getattr(p, f)) for p in parts]) for f in ("origin", "direction", "control", "control_radius")], chunk


@functools.cache
def _reference_fn():
    from tubejax.study import reference_case

    return jax.jit(jax.vmap(reference_case))


def dense_reference(args, block=8192):
    """The study's dense float64 reference on the cases: `(hit, distance, scale)`."""
    out = []
    n = args[0].shape[0]
    for lo in range(0, n, block):
        part = [np.asarray(x[lo : lo + block]) for x in args]
        m = part[0].shape[0]
        part = [np.concatenate([x, np.repeat(x[-1:], block - m, 0)]) for x in part]
        out.append([np.asarray(y)[:m] for y in _reference_fn()(*(jnp.asarray(x) for x in part))])
    return [np.concatenate(ys) for ys in zip(*out)]


def grazing_band(args, iterations):
    """Rays within the kernel's resolution of touching the piece: closer to the surface than
    the sphere moves over one final bracket, 2^-iterations `sphere_speed`
    (`tubejax.testing.tangency`: exact float64 critical values of g)."""
    from tubejax.testing import sphere_speed, tangency

    o, d, c, r = (np.asarray(x, np.float64) for x in args)
    _, close, _ = tangency(o, d / np.linalg.norm(d, axis=1, keepdims=True), c, r)
    return close < 2.0**-iterations * sphere_speed(c, r)


def tally(args, ref, cubic=False, examples=5):
    """Wrong hits of every kernel at every setting against `ref = (hit, distance, scale)`;
    for quadratic pieces in float32 also those outside the grazing band."""
    out = {}
    for label, dtype, it, tol in SETTINGS:
        it = halvings(it, cubic)
        band = grazing_band(args, it) if dtype == jnp.float32 else None
        for name in KERNELS:
            e = relative_errors(*run(name, cubic, dtype, it, args), *ref)
            wrong = np.flatnonzero(e > tol)
            row = {"tolerance": tol, "wrong_hits": int(len(wrong)), "hit_miss": int(np.isinf(e).sum()), "examples": [{"case": int(i), "error": float(e[i])} for i in wrong[:examples]]}
            if band is not None:
                row["wrong_outside_band"] = int(np.sum((e > tol) & ~band))
                row["examples_outside_band"] = [{"case": int(i), "error": float(e[i])} for i in np.flatnonzero((e > tol) & ~band)[:examples]]
            out[f"{name}_{label}"] = row
    return out


def quadratic(dist, chunks, seed):
    args, _ = study_chunks(dist, chunks, seed)
    t0 = time.perf_counter()
    ref = dense_reference(args)
    return {"cases": int(args[0].shape[0]), "study_chunks": chunks} | tally(args, ref) | {"seconds": time.perf_counter() - t0}


def hermite(c, r):
    """Bezier pieces (3 or 4 control points) as `tubejax.reference.Segments` (the same curves)."""
    from tubejax import reference

    k = c.shape[1] - 1  # Bezier degree: end tangents k (b1 - b0), k (b_n - b_{n-1})
    return reference.Segments(c[:, 0], k * (c[:, 1] - c[:, 0]), c[:, -1], k * (c[:, -1] - c[:, -2]), r[:, 0], k * (r[:, 1] - r[:, 0]), r[:, -1], k * (r[:, -1] - r[:, -2]))


def piece_scale(c, r):
    return np.linalg.norm(c[:, -1] - c[:, 0], axis=1) + np.abs(r).max(1)


def case_files():
    """Every case file of tests/data against `tubejax.reference` (independent brute force;
    quadratic pieces, and the truly cubic file with the `cubic` method) and, for quadratic
    pieces, against the study's dense reference too (`dense`): the brute force samples t at
    4,097 points and misses g > 0 intervals narrower than that (grazing rays), which the
    dense reference takes from the roots of g."""
    from tubejax import reference

    out = {}
    for path in sorted(DATA.glob("*.npz")):
        with np.load(path) as z:
            args = [np.asarray(z[k], np.float64) for k in ("origin", "direction", "control", "control_radius")]
        cubic = args[2].shape[1] == 4
        ref = reference.intersect_pairs(args[0], args[1], hermite(args[2], args[3]), samples=4097)
        row = {"cases": int(args[0].shape[0]), "cubic": cubic, "inside": int(ref["inside"].sum())}
        row["brute_force"] = tally(args, (ref["hit"], ref["distance"], piece_scale(args[2], args[3])), cubic)
        if not cubic:
            row["dense"] = tally(args, dense_reference(args))
        out[path.name] = row
    return out


def cubic_cases(dist, n, seed):
    """Truly cubic segments from the study's distribution: degree-elevated, inner controls
    perturbed by N(0, 0.15) of the piece's size, inner radii by U(0.7, 1.3)."""
    from tubejax.study import sample

    cs = sample(dist, jax.random.key(seed + 1), n)
    q, qr = np.asarray(cs.control), np.asarray(cs.control_radius)
    c, r = elevate(q), elevate(qr[..., None])[..., 0]
    size = piece_scale(q, qr)
    rng = np.random.default_rng(seed)
    c[:, 1:3] += rng.normal(0, 0.15, (n, 2, 3)) * size[:, None, None]
    r[:, 1:3] *= rng.uniform(0.7, 1.3, (n, 2))
    return [np.asarray(cs.origin), np.asarray(cs.direction), c, r]


def cubic(dist, n, seed, check_max=400):
    """Cubic method: where the kernels' answers differ, which one is right (`tubejax.reference`)."""
    from tubejax import reference

    args = cubic_cases(dist, n, seed)
    o, d, c, r = args
    size = piece_scale(c, r)
    out = {"cases": n}
    for label, dtype, it, tol in SETTINGS:
        res = {name: run(name, True, dtype, halvings(it, True), args) for name in KERNELS}
        kh, kd = res["kernel"]
        differ = np.zeros(n, bool)
        for name in ("before", "paper"):
            ph, pd = res[name]
            differ |= relative_errors(ph, pd, kh, kd, size) > tol
        ids = np.flatnonzero(differ)[:check_max]
        row = {"tolerance": tol, "differ": int(differ.sum()), "checked": int(len(ids))}
        if len(ids):
            ref = reference.intersect_pairs(o[ids], d[ids], hermite(c[ids], r[ids]), samples=4097)
            band = grazing_band([x[ids] for x in args], halvings(it, True)) if dtype == jnp.float32 else np.zeros(len(ids), bool)
            for name, (hh, dd) in res.items():
                wrong = relative_errors(hh[ids], dd[ids], ref["hit"], ref["distance"], size[ids]) > tol
                row[f"{name}_wrong"] = int(wrong.sum())
                row[f"{name}_wrong_outside_band"] = int(np.sum(wrong & ~band))
        out[label] = row
    return out


def adversarial(seed, seeds, steps):
    """The adversarial search's cases (`tubejax.study.adversarial_search`: every optimised
    case and its perturbed probes, for every target and interval kind), against the dense
    reference."""
    from tubejax.study import adversarial_search

    t0 = time.perf_counter()
    cases = adversarial_search(seed=seed, seeds_per_distribution=seeds, max_steps=steps)["cases"]
    args = [np.asarray(getattr(cases, f), np.float64) for f in ("origin", "direction", "control", "control_radius")]
    search = time.perf_counter() - t0
    return {"cases": int(args[0].shape[0]), "seeds_per_distribution": seeds, "max_steps": steps, "search_seconds": search} | tally(args, dense_reference(args))


def cost(pairs, repeat=7):
    """Tests/s of each kernel, compiled in this process and timed alternately (best of
    `repeat`): `bisection` pieces at 10 halvings, the same pieces elevated for `cubic` at 8."""
    from tubejax.bench import random_pairs

    rows = []
    for is_cubic, it in ((False, 10), (True, 8)):
        for dtype in (np.float32, np.float64):
            o, d, c, r = random_pairs(pairs, dtype=np.float64)
            if is_cubic:
                c, r = elevate(c), elevate(r[..., None])[..., 0]
            args = tuple(jnp.asarray(x, dtype) for x in (o, d, c, r))
            fns = {}
            for name in KERNELS:
                fn = kernel_fn(name, is_cubic)
                fns[name] = jax.jit(jax.vmap(lambda *x, fn=fn: fn(*x, iterations=it)))
                fns[name](*args).distance.block_until_ready()
            best = dict.fromkeys(fns, np.inf)
            for _ in range(repeat):
                for name, f in fns.items():
                    t0 = time.perf_counter()
                    f(*args).distance.block_until_ready()
                    best[name] = min(best[name], time.perf_counter() - t0)
            row = {"method": "cubic" if is_cubic else "bisection", "dtype": np.dtype(dtype).name, "iterations": it, "pairs": pairs}
            row |= {f"{name}_tests_per_second": pairs / best[name] for name in best}
            row["kernel_over_before"] = best["before"] / best["kernel"]
            row["kernel_over_paper"] = best["paper"] / best["kernel"]
            rows.append(row)
            print("cost", json.dumps(row), flush=True)
    return rows


def main(*, seed: int = 0, quick: bool = False, chunks: int = 1, cubic_cases_n: int = 20_000, adversarial_seeds: int = 2, adversarial_steps: int = 100, parts=PARTS, out: Path = OUT) -> dict:
    """Quadratic: the study's first `chunks` chunks (65,536 cases each) of every risk
    distribution; cubic: `cubic_cases_n` cases per distribution; adversarial: the search with
    `adversarial_seeds` seeds per distribution and `adversarial_steps` BFGS steps (quick:
    8,192 cases of the first chunk, 1,024 cubic, 20,000 pairs for the cost, 1 seed and 30
    steps)."""
    sys.path.insert(0, str(HERE))
    from _common import metadata, write_json

    res = metadata({"quick": quick, "chunks": chunks, "cubic_cases": cubic_cases_n, "adversarial_seeds": adversarial_seeds, "adversarial_steps": adversarial_steps, "parts": list(parts), "before": BEFORE}, seed)
    print("load", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(), flush=True)
    if "cost" in parts:
        res["cost"] = cost(20_000 if quick else 100_000)
    if "files" in parts:
        res["files"] = case_files()
        for k, v in res["files"].items():
            print("files", k, json.dumps({ref: {kk: vv["wrong_hits"] for kk, vv in v[ref].items()} for ref in ("brute_force", "dense") if ref in v}), flush=True)
    if "quadratic" in parts:
        res["quadratic"] = {}
        for dist in DISTRIBUTIONS:
            if quick:
                args, _ = study_chunks(dist, 1, seed)
                args = [x[:8192] for x in args]
                res["quadratic"][dist] = {"cases": 8192} | tally(args, dense_reference(args))
            else:
                res["quadratic"][dist] = quadratic(dist, chunks, seed)
            print("quadratic", dist, json.dumps({k: v["wrong_hits"] if isinstance(v, dict) else v for k, v in res["quadratic"][dist].items()}), flush=True)
    if "adversarial" in parts:
        res["adversarial"] = adversarial(seed, *((1, 30) if quick else (adversarial_seeds, adversarial_steps)))
        print("adversarial", json.dumps({k: v["wrong_hits"] if isinstance(v, dict) else v for k, v in res["adversarial"].items()}), flush=True)
    if "cubic" in parts:
        res["cubic"] = {}
        for dist in DISTRIBUTIONS:
            res["cubic"][dist] = cubic(dist, 1024 if quick else cubic_cases_n, seed)
            print("cubic", dist, json.dumps(res["cubic"][dist]), flush=True)
    write_json("kernel_repair", res, out)
    return res


@block("cost", data="kernel_repair_cost")
def doc_cost(res: dict) -> str:
    """Tests/s of the three kernels and the ratios, then what the guarantee costs by piece."""
    rows, slow = [], {}
    for r in res["cost"]:
        rates = [f"{r[f'{k}_tests_per_second'] / 1e3:.0f}k" for k in KERNELS]
        rows.append([r["method"], r["dtype"], *rates, f"{r['kernel_over_before']:.2f}", f"{r['kernel_over_paper']:.2f}"])
        slow.setdefault(r["method"], []).append(1 / r["kernel_over_before"])
    pairs = res["cost"][0]["pairs"]
    its = ", ".join(f"{m} at {r['iterations']}" for m, r in {r["method"]: r for r in res["cost"]}.items())
    costs = "; ".join(f"{m} pieces {min(v):.2f}x to {max(v):.2f}x" for m, v in slow.items())
    return (
        f"Tests per second on {pairs:,} `tubejax.bench.random_pairs` (quadratic pieces; the same pieces degree-elevated for `cubic`; {its} halvings),\n"
        f"each kernel compiled in the same process and timed alternately, best of 7 (`{res['command']}`; load average {load_range(res)}\n"
        "on 2 shared cores, so the ratios are the figures, not the rates):\n\n"
        + table(["method", "dtype", *KERNELS, "kernel / before", "kernel / paper"], rows)
        + f"\n\nThe guarantee's cost, the kernel's time over the \"before\" baseline's: {costs}."
    )


def _wrong(tallies, label, band=False) -> str:
    """'before / paper / kernel' wrong hits of one setting, with those outside the band."""
    rows = [tallies[f"{k}_{label}"] for k in KERNELS]
    return " / ".join(f"{r['wrong_hits']}" + (f" ({r['wrong_outside_band']})" if band and "wrong_outside_band" in r else "") for r in rows)


QUADRATIC_HEAD = ["cases", "n", "float64, 40 halvings", "float32, default count (outside the band)"]


def _quadratic_row(label: str, n: int, tallies: dict) -> list:
    return [label, count(n), _wrong(tallies, SETTINGS[0][0]), _wrong(tallies, SETTINGS[1][0], band=True)]


@block("quadratic", data="kernel_repair_quadratic")
def doc_quadratic(res: dict) -> str:
    """The study's first chunks of each risk distribution against the dense reference."""
    rows = [_quadratic_row(f"study chunks 0-{v['study_chunks'] - 1}, `{d}`", v["cases"], v) for d, v in res["quadratic"].items()]
    seconds = sum(v["seconds"] for v in res["quadratic"].values())
    return (
        f"The study's first {res['config']['chunks']} chunks of each risk distribution (`{res['command']}`, load average {load_range(res)}; "
        f"{seconds / 60:.0f} min), wrong hits before / paper / kernel:\n\n" + table(QUADRATIC_HEAD, rows)
    )


@block("adversarial", data="kernel_repair_adversarial")
def doc_adversarial(res: dict) -> str:
    """The adversarial search's cases against the dense reference (quadratic pieces)."""
    a = res["adversarial"]
    label = f"adversarial search ({a['seeds_per_distribution']} seed per distribution, {a['max_steps']} steps, with probes)"
    return (
        f"The adversarial search (`{res['command']}`, load average {load_range(res)}; {a['search_seconds']:.0f} s of search), wrong hits before / paper / kernel:\n\n"
        + table(QUADRATIC_HEAD, [_quadratic_row(label, a["cases"], a)])
    )


@block("files", data="kernel_repair_files_cubic")
def doc_files(res: dict) -> str:
    """The quadratic case files against the dense reference, then against the brute force."""
    files = {k: v for k, v in res["files"].items() if not v["cubic"]}
    rows = [_quadratic_row(f"`{k}`", v["cases"], v["dense"]) for k, v in files.items()]
    brute = [f"`{k}` {_wrong(v['brute_force'], SETTINGS[0][0])}" for k, v in files.items() if any(v["brute_force"][f"{n}_{SETTINGS[0][0]}"]["wrong_hits"] for n in KERNELS)]
    return (
        f"Quadratic case files of `tests/data` (`{res['command']}`, load average {load_range(res)}), wrong hits before / paper / kernel against the dense reference:\n\n"
        + table(QUADRATIC_HEAD, rows)
        + "\n\nAgainst the independent brute force (`tubejax.reference`, 4,097 samples of t), float64 at 40 halvings, before / paper / kernel: "
        + ("; ".join(brute) if brute else "no wrong hit in any file")
        + "."
    )


@block("cubic", data="kernel_repair_files_cubic")
def doc_cubic(res: dict) -> str:
    """Truly cubic pieces: wrong hits of each kernel where their answers differ, and the cubic case files."""

    def cell(row):
        w = " / ".join(str(row.get(f"{k}_wrong", 0)) for k in KERNELS)
        checked = f", {row['checked']} checked" if row["checked"] < row["differ"] else ""
        return f"{w} (of {count(row['differ'])} that differ{checked})" if row["differ"] else w

    labels = [s[0] for s in SETTINGS]
    rows = [[f"`{d}`", count(v["cases"]), *(cell(v[label]) for label in labels)] for d, v in res["cubic"].items()]
    rows += [[f"`{k}`", count(v["cases"]), *(_wrong(v["brute_force"], label) for label in labels)] for k, v in res["files"].items() if v["cubic"]]
    outside = {d: v[labels[1]].get("kernel_wrong_outside_band") for d, v in res["cubic"].items() if v[labels[1]].get("kernel_wrong")}
    band = "; ".join(f"`{d}` {n}" for d, n in outside.items())
    return (
        f"`{res['command']}` (load average {load_range(res)}), wrong hits before / paper / kernel:\n\n"
        + table(["cases", "n", "float64, 40 halvings", "float32, the method's default count"], rows)
        + (f"\n\nThe kernel's float32 wrong hits outside the grazing band: {band}." if outside else "")
    )


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--chunks", type=int, default=1, help="quadratic: study chunks (65,536 cases) per distribution")
    p.add_argument("--cubic-cases", type=int, default=20_000, help="cubic cases per distribution")
    p.add_argument("--adversarial-seeds", type=int, default=2, help="adversarial search: seeds per distribution")
    p.add_argument("--adversarial-steps", type=int, default=100, help="adversarial search: BFGS steps")
    p.add_argument("--parts", default=",".join(PARTS), help="comma-separated: " + ", ".join(PARTS))
    p.add_argument("--out", type=Path, default=None, help=f"output JSON (default {OUT.relative_to(HERE.parent)})")
    p.add_argument("--record", action="store_true", help="write the result of record, docs/data/kernel_repair[_PARTS].json, and regenerate the docs blocks drawn from it")
    a = p.parse_args()
    from _common import out_path

    parts = tuple(a.parts.split(","))
    name = "kernel_repair" if set(parts) == set(PARTS) else "_".join(("kernel_repair", *parts))  # one record per set of parts run together
    main(seed=a.seed, quick=a.quick, chunks=a.chunks, cubic_cases_n=a.cubic_cases, adversarial_seeds=a.adversarial_seeds, adversarial_steps=a.adversarial_steps, parts=parts, out=out_path(a, name) or OUT)
