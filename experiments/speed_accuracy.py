"""Speed against accuracy: error (against the true cubic tube) vs throughput, per method
and iteration count, with the Pareto front; Embree's round Hermite curves and tessellated
tubes as peers.

Throughput: ray / *segment* tests per second in float32 on this CPU (JAX, jit + vmap over
pairs, best of 3); a split method makes two sub-segment tests per segment. Error: 99th
percentile and median of |distance - reference| / radius over the rays that hit both, the
reference being the float64 cubic tube (`tubejax.reference`), so the split methods carry
the split's own error (floor ~1e-2 r).

Peers (`experiments/_embree.py`, `experiments/_tessellation.py`):
- Embree: `rtcIntersect1` per ray through ctypes, each pair in a scene of its own, the
  curve plus spheres at its two nodes (Embree's round curves are open-ended; the bare curve
  is recorded too, and a constant-radius run that checks the harness). Throughput with the
  Python call overhead (a lower bound) and without it (the same call doing no traversal).
  Its remaining error is the swept circle against the swept sphere: about k^2/2 of the
  radius for a radius slope k = |dr/ds|.
- Tessellated swept circles (the paper's baseline): rings of 6..30 vertices, 1..6 intervals
  per segment, hemisphere caps, Moller-Trumbore in JAX over the segment's triangles.
GLSL (`glsl_points`, second panel): per method and iteration count, the error of the GLSL
twin (`tubejax.gl.intersect_pairs`, float32, the same pairs and reference) against the time
per frame of `tubejax.gl.TubeRenderer` (draw + glFinish) on the furball of
`tubejax.bench.bench_render` (the paper's far and close orbits; median over the frames,
best of 2 (quick) or 3 interleaved rounds) on
the OpenGL driver found (llvmpipe here: a CPU rasteriser sharing the 2 cores, so the
times rank the methods, they are not GPU times). `--no-glsl` skips it.

    python experiments/speed_accuracy.py [--quick] [--pairs N] [--no-glsl]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments._common import FIGS, metadata, out_path, parser, save_figure, write_json  # noqa: E402
from experiments._docs import block, load_range, num, table  # noqa: E402


def time_method(method, o, d, ctrl, rad, iterations, repeat=3):
    import jax
    import jax.numpy as jnp

    from tubejax.methods import get_method

    m = get_method(method)
    pair = lambda o, d, c, r, it: m.intersect(o, d, c, r, iterations=it)  # noqa: E731
    fn = jax.jit(jax.vmap(jax.vmap(pair, in_axes=(None, None, 0, 0, None)), in_axes=(0, 0, 0, 0, None)))
    args = [jnp.asarray(a, jnp.float32) for a in (o, d, ctrl, rad)]
    rows = []
    fn(*args, jnp.int32(iterations[0])).distance.block_until_ready()
    for it in iterations:
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            h = fn(*args, jnp.int32(it))
            h.distance.block_until_ready()
            best = min(best, time.perf_counter() - t0)
        rows.append((it, best, h))
    return rows


def glsl_points(o, d, seg, ref, r, quick):
    """GLSL points: error of `intersect_pairs` on the pairs and frame time of the renderer,
    per GLSL method and iteration count; `{"glsl": {...config}, "glsl_points": [...]}`, or
    `{"glsl_error": why}` without an OpenGL 4.3 context."""
    from tubejax import datasets, orbit_camera
    from tubejax.gl import TubeRenderer, default_context, intersect_pairs
    from tubejax.methods import GLSL_METHODS, METHODS
    from tubejax.testing import bezier_pieces, errors

    try:
        ctx = default_context()
    except RuntimeError as exc:
        return {"glsl_error": str(exc)}
    segments, side, frames, rounds = (2000, 256, 3, 2) if quick else (10000, 512, 8, 3)
    tubes = datasets.furball(n_tubes=max(1, segments // 100), n_segments=segments, seed=0)
    cams = [orbit_camera(tubes, angle=360.0 * k / frames, view=view, width=side, height=side) for view in ("far", "close") for k in range(frames)]
    config = {"renderer": ctx.info["GL_RENDERER"], "gl_version": ctx.info["GL_VERSION"], "scene": f"furball {tubes.num_segments} segments", "pixels": [side, side], "frames": len(cams), "views": ["far", "close"]}
    n = len(o)
    points, renderers = [], {}
    try:
        for name in GLSL_METHODS:
            m = METHODS[name]
            ctrl, rad, t0, dt = bezier_pieces(seg, m.control_points)
            pieces = ctrl.shape[1]
            renderers[name] = TubeRenderer(tubes, ctx=ctx, method=name)
            for it in m.iterations[::3] if quick else m.iterations[::2]:
                h = intersect_pairs(np.repeat(o, pieces, 0), np.repeat(d, pieces, 0), ctrl.reshape(-1, m.control_points, 3), rad.reshape(-1, m.control_points), iterations=it, method=name, ctx=ctx)
                dist = np.where(h.hit, h.distance.astype(np.float64), np.inf).reshape(n, pieces)
                k = np.argmin(dist, axis=1)
                rows = np.arange(n)
                hit = np.isfinite(dist[rows, k])
                tt = t0[k] + dt * h.t.astype(np.float64).reshape(n, pieces)[rows, k]
                e = errors(ref, hit, dist[rows, k], tt, h.normal.astype(np.float64).reshape(n, pieces, 3)[rows, k], r)
                points.append({"method": name, "iterations": int(it), "frame_ms_rounds": [], **e})
        # Timing rounds over all configurations in turn, so drifting load on the shared CPU
        # hits every method alike; a configuration's time is its best round's median.
        for _ in range(rounds):
            for p in points:
                ms = 1e3 * renderers[p["method"]].time_frames(cams, iterations=p["iterations"])
                p["frame_ms_rounds"].append(ms.tolist())
    finally:
        for rr in renderers.values():
            rr.release()
    for p in points:
        p["frame_ms"] = float(min(np.median(x) for x in p["frame_ms_rounds"]))
        print(f"glsl {p['method']:15s} {p['iterations']:3d} {p['frame_ms']:9.1f} ms/frame p99 {p['distance_rel_p99']:.2e} med {p['distance_rel_median']:.2e} miss {p['missed']} false {p['false_hits']}", flush=True)
    config["rounds"] = rounds
    return {"glsl": config, "glsl_points": points, "glsl_pareto": pareto([{**p, "segment_tests_per_second": 1.0 / p["frame_ms"]} for p in points])}


def main(*, seed: int = 0, quick: bool = False, out=None, pairs=None, glsl: bool = True) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from experiments import _tessellation as tess
    from tubejax import reference
    from tubejax.methods import METHODS
    from tubejax.testing import bezier_pieces, errors, rays_at, realistic_segments

    n = pairs or (2000 if quick else 10000)
    seg = realistic_segments(n, seed=seed)
    o, d = rays_at(seg, seed=seed + 1)
    ref = reference.intersect_pairs(o, d, seg)
    r = seg.radius(ref["t"][:, None])[:, 0]
    levels = tess.LEVELS[::2] if quick else tess.LEVELS
    result = metadata({"pairs": n, "dtype": "float32", "split_constant": 0.25, "iterations": {k: list(m.iterations) for k, m in METHODS.items()}, "tessellation_levels": levels}, seed)
    points = []
    for name, m in METHODS.items():
        ctrl, rad, t0, dt = bezier_pieces(seg, m.control_points)
        its = m.iterations[::2] if quick else m.iterations
        for it, sec, h in time_method(name, o, d, ctrl, rad, its):
            dist = np.where(np.asarray(h.hit), np.asarray(h.distance, np.float64), np.inf)
            k = np.argmin(dist, axis=1)
            rows = np.arange(n)
            hit = np.isfinite(dist[rows, k])
            e = errors(ref, hit, dist[rows, k], t0[k] + dt * np.asarray(h.t, np.float64)[rows, k], np.asarray(h.normal, np.float64)[rows, k], r)
            points.append({"method": name, "iterations": int(it), "seconds": sec, "segment_tests_per_second": n / sec, **e})
            print(f"{name:15s} {it:3d} {n / sec:10.4g}/s p99 {e['distance_rel_p99']:.2e} med {e['distance_rel_median']:.2e} miss {e['missed']} false {e['false_hits']}", flush=True)
    for ring, intervals in levels:
        mesh = tess.swept_circle_mesh(seg, ring, intervals)
        hit, dist, t, nrm, sec = tess.intersect_pairs(o, d, mesh, repeat=2)
        e = errors(ref, hit, dist, t, nrm, r)
        points.append({"method": "tessellated swept circles", "iterations": 0, "level": f"{ring}x{intervals}", "triangles": tess.triangles(ring, intervals), "seconds": sec, "segment_tests_per_second": n / sec, **e})
        print(f"tessellated {ring}x{intervals} {n / sec:10.4g}/s p99 {e['distance_rel_p99']:.2e} med {e['distance_rel_median']:.2e} miss {e['missed']} false {e['false_hits']}", flush=True)
    try:
        result.update(embree(seg, o, d, ref, r, points, seed))
    except (ImportError, RuntimeError, OSError) as exc:
        result["embree_error"] = str(exc)
    result["points"] = points
    result["pareto"] = pareto(points)
    if glsl:
        result.update(glsl_points(o, d, seg, ref, r, quick))
    path = write_json("speed_accuracy", result, out)
    plot(result, FIGS / "speed_accuracy.png")
    print("wrote", path)
    return result


def embree(seg, o, d, ref, r, points, seed):
    """Embree points (appended to `points`) and the records of the open-ended curve and of
    the constant-radius harness check."""
    from experiments._embree import intersect_pairs as embree_pairs
    from tubejax import reference
    from tubejax.testing import errors, rays_at, realistic_segments

    n = len(seg)
    res = embree_pairs(o, d, seg, caps=True)
    e = errors(ref, np.isfinite(res["distance"]), res["distance"], res["t"], res["normal"], r)
    sec, ovh = res["seconds"], res["call_overhead"]
    points.append({"method": "embree round hermite + end spheres", "iterations": 0, "seconds": sec, "segment_tests_per_second": n / sec, "call_overhead_s": ovh, **e})
    points.append({"method": "embree, less ctypes call cost", "iterations": 0, "seconds": sec - n * ovh, "segment_tests_per_second": n / max(sec - n * ovh, 1e-9), **e})
    print(f"embree {n / sec:.4g}/s ({n / max(sec - n * ovh, 1e-9):.4g}/s less call cost) p99 {e['distance_rel_p99']:.2e} med {e['distance_rel_median']:.2e} miss {e['missed']}", flush=True)
    # Where the remaining error comes from: the local radius slope k = |dr/ds| at the hit.
    t = ref["t"]
    h = 1e-6
    dp = (seg.position(np.clip(t + h, 0, 1)[:, None]) - seg.position(np.clip(t - h, 0, 1)[:, None]))[:, 0]
    dr = (seg.radius(np.clip(t + h, 0, 1)[:, None]) - seg.radius(np.clip(t - h, 0, 1)[:, None]))[:, 0]
    k = np.abs(dr) / np.maximum(np.linalg.norm(dp, axis=1), 1e-30)
    both = np.isfinite(res["distance"]) & ref["hit"]
    rel = np.abs(np.where(both, res["distance"], 0.0) - np.where(both, ref["distance"], 0.0)) / r
    by_slope = []
    for lo, hi in ((0, 0.02), (0.02, 0.05), (0.05, 0.1), (0.1, 0.2), (0.2, np.inf)):
        m = both & (k >= lo) & (k < hi) & (t > 0) & (t < 1)
        if m.sum() >= 5:
            by_slope.append({"slope": [lo, hi], "rays": int(m.sum()), "median": float(np.median(rel[m])), "p99": float(np.percentile(rel[m], 99)), "median_k2_half": float(np.median(k[m] ** 2 / 2))})
    bare = embree_pairs(o, d, seg, caps=False)
    eb = errors(ref, np.isfinite(bare["distance"]), bare["distance"], bare["t"], bare["normal"], r)
    interior = (t > 0) & (t < 1)
    eb_int = errors({key: v[interior] for key, v in ref.items()}, np.isfinite(bare["distance"])[interior], bare["distance"][interior], bare["t"][interior], bare["normal"][interior], r[interior])
    # Harness check: constant radius, no radius slope, so swept circle = swept sphere.
    m = min(n, 2000)
    sc = realistic_segments(m, seed=seed + 7, radius=(0.1, 0.1), radius_slope=0.0)
    oc, dc = rays_at(sc, seed=seed + 8)
    rc = reference.intersect_pairs(oc, dc, sc)
    cc = embree_pairs(oc, dc, sc, caps=True)
    ec = errors(rc, np.isfinite(cc["distance"]), cc["distance"], cc["t"], cc["normal"], np.full(m, 0.1))
    print("embree open ends:", {k_: eb[k_] for k_ in ("missed", "distance_rel_p99")}, "constant radius:", {k_: ec[k_] for k_ in ("missed", "false_hits", "distance_rel_median", "distance_rel_max")}, flush=True)
    return {"embree_error_by_radius_slope": by_slope, "embree_open_ends": eb, "embree_open_ends_interior_hits": eb_int, "embree_constant_radius_check": ec}


def pareto(points, key="distance_rel_p99"):
    """Indices of the measured points no other beats in both throughput and error (the
    Embree estimate less the ctypes call cost is left out: it is derived, not measured)."""
    keep = []
    points = [p if "less" not in p["method"] else {**p, "segment_tests_per_second": 0.0} for p in points]
    for i, p in enumerate(points):
        if p["segment_tests_per_second"] == 0.0:
            continue
        dominated = any(q["segment_tests_per_second"] >= p["segment_tests_per_second"] and q[key] <= p[key] and (q["segment_tests_per_second"] > p["segment_tests_per_second"] or q[key] < p[key]) for q in points)
        if not dominated:
            keep.append(i)
    return keep


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = result["points"]
    gpts = result.get("glsl_points") or []
    if gpts:
        fig, (ax, gx) = plt.subplots(1, 2, figsize=(14, 5.5), gridspec_kw={"width_ratios": [1.35, 1]})
    else:
        fig, ax = plt.subplots(figsize=(8, 5.5))
    names = list(dict.fromkeys(p["method"] for p in pts))
    floor = 1e-9
    for k, name in enumerate(names):
        sel = [p for p in pts if p["method"] == name]
        x = [p["segment_tests_per_second"] for p in sel]
        y = [max(p["distance_rel_p99"], floor) for p in sel]
        style = {"mfc": "none"} if "less" in name else {}
        ax.plot(x, y, "o-" if len(sel) > 1 else "s", label=name, color=f"C{k}", ms=4 if len(sel) > 1 else 6, **style)
        for p, xx, yy in zip(sel, x, y):
            label = p.get("level") or (str(p["iterations"]) if p["iterations"] else "")
            if label:
                ax.annotate(label, (xx, yy), fontsize=6, xytext=(2, 2), textcoords="offset points")
    front = sorted((pts[i] for i in result["pareto"]), key=lambda p: p["segment_tests_per_second"])
    ax.plot([p["segment_tests_per_second"] for p in front], [max(p["distance_rel_p99"], floor) for p in front], "k--", lw=1, label="Pareto front")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("ray / segment tests per second (float32, 2-core CPU)")
    ax.set_ylabel("99th pct |distance error| / radius vs the cubic tube")
    ax.set_title("Speed against accuracy (labels: iterations; tessellation: ring vertices x intervals)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    if gpts:
        jax_names = list(dict.fromkeys(p["method"] for p in pts))
        for name in dict.fromkeys(p["method"] for p in gpts):
            sel = [p for p in gpts if p["method"] == name]
            color = f"C{jax_names.index(name)}" if name in jax_names else None
            x = [p["frame_ms"] for p in sel]
            y = [max(p["distance_rel_p99"], floor) for p in sel]
            gx.plot(x, y, "o-", label=name, color=color, ms=4)
            for p, xx, yy in zip(sel, x, y):
                gx.annotate(str(p["iterations"]), (xx, yy), fontsize=6, xytext=(2, 2), textcoords="offset points")
        gfront = sorted((gpts[i] for i in result.get("glsl_pareto", [])), key=lambda p: p["frame_ms"])
        gx.plot([p["frame_ms"] for p in gfront], [max(p["distance_rel_p99"], floor) for p in gfront], "k--", lw=1, label="Pareto front")
        cfg = result["glsl"]
        gx.set_xscale("log")
        gx.set_yscale("log")
        gx.set_xlabel(f"ms per frame ({cfg['scene']}, {cfg['pixels'][0]}x{cfg['pixels'][1]} px, far + close orbits, median)")
        gx.set_ylabel("99th pct |distance error| / radius (GLSL twin, same pairs)")
        gx.set_title(f"GLSL renderer on {cfg['renderer'].split(' (')[0]} (shared CPU; labels: iterations)", fontsize=9)
        gx.legend(fontsize=7)
        gx.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def _rows(points, counts, cols):
    """One row per method: its counts, and per column the values at those counts."""
    groups = {}
    for p, c in zip(points, counts):
        groups.setdefault(p["method"], []).append((p, c))
    return [[name, " / ".join(c for _, c in pcs), *(" / ".join(f(p) for p, _ in pcs) for _, f in cols)] for name, pcs in groups.items()]


@block("results")
def doc_results(d: dict) -> str:
    """Both panels as tables (values in the order of the counts) and their Pareto fronts."""
    levels = iter(d["config"]["tessellation_levels"])
    counts = [str(p["iterations"]) if p["iterations"] else "%dx%d" % tuple(next(levels)) if p["method"].startswith("tessellated") else "-" for p in d["points"]]
    err = ("p99 error / r", lambda p: num(p["distance_rel_p99"]))
    miss = ("missed + false hits", lambda p: str(p["missed"] + p["false_hits"]))
    speed = ("segment tests / s", lambda p: num(p["segment_tests_per_second"]))
    front = ", ".join(f"{d['points'][i]['method']} {counts[i]}".removesuffix(" -") for i in d["pareto"])
    out = [
        f"`{d['command']}` ({d['config']['pairs']:,} pairs, {d['config']['dtype']}; load average {load_range(d)}). "
        "JAX: per method its iteration counts (tessellation: ring vertices x intervals per segment) and the figures at each count:",
        "",
        table(["method", "iterations", err[0], miss[0], speed[0]], _rows(d["points"], counts, [err, miss, speed])),
        "",
        f"JAX Pareto front: {front}.",
    ]
    if d.get("glsl_points"):
        g, gp = d["glsl"], d["glsl_points"]
        ms = ("ms per frame", lambda p: num(p["frame_ms"]))
        gfront = ", ".join(f"{gp[i]['method']} {gp[i]['iterations']}" for i in d["glsl_pareto"])
        out += [
            "",
            f"GLSL on {g['renderer']}: the twin's error on the same pairs against the renderer's time per frame ({g['scene']}, "
            f"{g['pixels'][0]}x{g['pixels'][1]}, {' and '.join(g['views'])} orbits, {g['frames']} frames, median, best of {g['rounds']} interleaved rounds):",
            "",
            table(["method", "iterations", err[0], miss[0], ms[0]], _rows(gp, [str(p["iterations"]) for p in gp], [err, miss, ms])),
            "",
            f"GLSL Pareto front: {gfront}.",
        ]
    return "\n".join(out)


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    ap.add_argument("--pairs", type=int, default=None, help="ray / segment pairs (default 10000, 2000 with --quick)")
    ap.add_argument("--no-glsl", action="store_true", help="skip the GLSL points (second panel)")
    a = ap.parse_args()
    main(seed=a.seed, quick=a.quick, out=out_path(a, "speed_accuracy"), pairs=a.pairs, glsl=not a.no_glsl)
