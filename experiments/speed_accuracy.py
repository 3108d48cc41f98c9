"""Speed against accuracy: error (against the true cubic tube) vs throughput, per method
and iteration count, with the Pareto front; Embree's round Hermite curves as a peer.

Throughput: ray / *segment* tests per second in float32 on this CPU (JAX, jit + vmap over
pairs, best of 3); a split method makes two sub-segment tests per segment. Error: 99th
percentile and median of |distance - reference| / radius over the rays that hit both, the
reference being the float64 cubic tube (`tubejax.reference`), so the split methods carry
the split's own error (floor ~1e-2 r). Embree: `rtcIntersect1` per ray through ctypes (its
throughput includes the Python call overhead: a lower bound). Not done here: GLSL per-frame
times, tessellated tubes.

    python experiments/speed_accuracy.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments._common import FIGS, metadata, write_json  # noqa: E402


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


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from tubejax import reference
    from tubejax.methods import METHODS
    from tubejax.methods.cases import bezier_pieces, errors, rays_at, realistic_segments

    n = 2000 if quick else 10000
    seg = realistic_segments(n, seed=seed)
    o, d = rays_at(seg, seed=seed + 1)
    ref = reference.intersect_pairs(o, d, seg)
    r = seg.radius(ref["t"][:, None])[:, 0]
    result = metadata({"pairs": n, "dtype": "float32", "split_constant": 0.25, "iterations": {k: list(m.iterations) for k, m in METHODS.items()}}, seed)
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
    try:
        from experiments._embree import intersect_pairs as embree_pairs

        dist, sec = embree_pairs(o, d, seg)
        hit = np.isfinite(dist)
        e = errors(ref, hit, dist, np.zeros(n), np.zeros((n, 3)), r)
        points.append({"method": "embree round hermite", "iterations": 0, "seconds": sec, "segment_tests_per_second": n / sec, **e})
        print("embree", n / sec, e, flush=True)
    except (ImportError, RuntimeError, OSError) as exc:
        result["embree_error"] = str(exc)
    result["points"] = points
    result["pareto"] = pareto(points)
    path = write_json("speed_accuracy", result, out)
    plot(result, FIGS / "speed_accuracy.png")
    print("wrote", path)
    return result


def pareto(points, key="distance_rel_p99"):
    """Indices of the points no other point beats in both throughput and error."""
    keep = []
    for i, p in enumerate(points):
        dominated = any(q["segment_tests_per_second"] >= p["segment_tests_per_second"] and q[key] <= p[key] and (q["segment_tests_per_second"] > p["segment_tests_per_second"] or q[key] < p[key]) for q in points)
        if not dominated:
            keep.append(i)
    return keep


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = result["points"]
    fig, ax = plt.subplots(figsize=(8, 5.5))
    names = list(dict.fromkeys(p["method"] for p in pts))
    floor = 1e-9
    for k, name in enumerate(names):
        sel = [p for p in pts if p["method"] == name]
        x = [p["segment_tests_per_second"] for p in sel]
        y = [max(p["distance_rel_p99"], floor) for p in sel]
        ax.plot(x, y, "o-" if len(sel) > 1 else "s", label=name, color=f"C{k}", ms=4)
        for p, xx, yy in zip(sel, x, y):
            if p["iterations"]:
                ax.annotate(str(p["iterations"]), (xx, yy), fontsize=6, xytext=(2, 2), textcoords="offset points")
    front = sorted((pts[i] for i in result["pareto"]), key=lambda p: p["segment_tests_per_second"])
    ax.plot([p["segment_tests_per_second"] for p in front], [max(p["distance_rel_p99"], floor) for p in front], "k--", lw=1, label="Pareto front")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("ray / segment tests per second (float32, 2-core CPU)")
    ax.set_ylabel("99th pct |distance error| / radius vs the cubic tube")
    ax.set_title("Speed against accuracy (labels: iterations)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    main(seed=a.seed, quick=a.quick, out=a.out)
