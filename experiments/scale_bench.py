"""`tubejax.trace` (JAX, BVH), the compute-shader BVH frame (GLSL) and Embree on the same
furball scenes and rays, in one process (`tubejax.bench.bench_scale`), as a JSON and the
tables of docs/scale.md.

    python experiments/scale_bench.py [--quick] [--brute] [--record]

Furballs of 1e3, 1e4 and 1e5 segments at 512 x 512, far and close orbit cameras, then the
787,327-segment furball at 1920 x 1080, far (`--quick`: 1e3 and 1e4 at 256 x 256, no frame).
`trace` runs in three configurations (`tubejax.bench.TRACE_CONFIGS`: the default, per-ray
traversal, and per-ray traversal one chunk at a time without chord capsules), interleaved.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _common import metadata, out_path, parser, write_json  # noqa: E402
from _docs import block, count, load_range, num, table  # noqa: E402


def main(*, seed: int = 0, quick: bool = False, brute: bool = False, out=None) -> dict:
    from tubejax.bench import bench_scale

    cfg = dict(sizes=(1_000, 10_000), side=256, frame_segments=0) if quick else dict(sizes=(1_000, 10_000, 100_000), side=512, frame_segments=787_327)
    res = metadata({"quick": quick, "brute": brute, **cfg}, seed)
    res["load_average_start"] = os.getloadavg()
    res["rows"] = bench_scale(**cfg, brute=brute)
    res["load_average_end"] = os.getloadavg()
    print("wrote", write_json("scale_bench", res, out))
    return res


def _rows(res, path):
    return [r for r in res["rows"] if r["path"] == path]


def _find(res, path, segments, view):
    for r in _rows(res, path):
        if r["segments"] == segments and r["view"] == view:
            return r
    return None


@block("figures")
def doc_figures(res: dict) -> str:
    """Rays/s of Embree, `trace` and the compute frame per scene and view, ratios to Embree."""
    rows = []
    for e in _rows(res, "embree"):
        n, v = e["segments"], e["view"]
        jax, gl = _find(res, "jax-trace", n, v), _find(res, "glsl-frame-sah", n, v)
        size = f"{n:,}" if e["width"] == e["height"] == res["config"]["side"] else f"{n:,}, {e['width']}x{e['height']}"
        rows.append([size, v, num(e["rays_per_s"] / 1e6, 3), num(jax["rays_per_s"]) if jax else "-", f"**{jax['ratio_to_embree']:.3f}**" if jax else "-",
                     num(gl["rays_per_s"]) if gl else "-", f"{gl['ratio_to_embree']:.3f}" if gl else "-", f"{100 * (jax or gl)['hit_agreement_embree']:.3f}%"])
    head = ["segments", "view", "Embree Mrays/s", "`trace` (JAX) rays/s", "JAX / Embree", "compute frame (GLSL) rays/s", "GLSL / Embree", "hit mask = Embree's"]
    return f"`{res['command']}`, load average {load_range(res)}:\n\n" + table(head, rows)


@block("configs")
def doc_configs(res: dict) -> str:
    """`trace` per configuration: seconds, speed-up of the default, and its stages."""
    rows = []
    for r in _rows(res, "jax-trace") + _rows(res, "jax-trace-per-ray") + _rows(res, "jax-trace-serial"):
        up = "1" if r["path"] == "jax-trace" else num(r["speedup_of_default"])
        same = "" if r["path"] == "jax-trace" else ("yes" if r["hits_equal_default"] else "**no**")
        rows.append([f"{r['segments']:,}", r["view"], r["path"].replace("jax-trace", "default").replace("default-", ""), num(r["seconds"]), up, same,
                     num(r["traverse_s"]), num(r["sort_s"]), num(r["kernel_s"]), num(r["candidates"] / r["rays"])])
    rows.sort(key=lambda x: (int(x[0].replace(",", "")), x[1] != "far"))
    head = ["segments", "view", "configuration", "s", "default faster by", "hits equal", "traverse s", "host step s", "kernel s", "candidates / ray"]
    return table(head, rows)


@block("acceptance")
def doc_acceptance(res: dict) -> str:
    """Issue 10's figures from this run: ratios to Embree at 1e5 segments and for the Furball
    frame, and the growth of the far frame time from 1e4 segments to the largest set."""
    rows = []
    for path, label, goal in (("jax-trace", "`trace` (JAX) / Embree rays/s", 0.1), ("glsl-frame-sah", "compute frame (GLSL) / Embree rays/s", 1.0)):
        for v in ("far", "close"):
            r = _find(res, path, 100_000, v)
            if r:
                rows.append([f"{label}, 100,000 segments, {v}", f">= {num(goal)}", f"{r['ratio_to_embree']:.3f}", "yes" if r["ratio_to_embree"] >= goal else "no"])
    big = max((r["segments"] for r in _rows(res, "embree")), default=0)
    frame = _find(res, "glsl-frame-sah", big, "far")
    if frame and big > 100_000:
        rows.append([f"compute frame / Embree rays/s, {big:,} segments, {frame['width']}x{frame['height']} far", ">= 1", f"{frame['ratio_to_embree']:.3f}", "yes" if frame["ratio_to_embree"] >= 1 else "no"])
        for path, label in (("glsl-frame-sah", "compute frame"), ("embree", "Embree")):
            a, b = _find(res, path, 10_000, "far"), _find(res, path, big, "far")
            if a and b:
                growth = a["rays_per_s"] / b["rays_per_s"]  # time per ray (the frames differ in size)
                rows.append([f"{label}: time per ray, far, 10,000 -> {big:,} segments", "<= 3x", f"{growth:.1f}x", "yes" if growth <= 3 else "no"])
    return table(["figure (issue 10)", "wanted", "this run", "reached"], rows)


@block("build")
def doc_build(res: dict) -> str:
    """BVH build seconds and memory against Embree's build."""
    seen, rows = set(), []
    for e in _rows(res, "embree"):
        n = e["segments"]
        if n in seen:
            continue
        seen.add(n)
        sah, mort = _find(res, "glsl-frame-sah", n, e["view"]), _find(res, "glsl-frame-morton", n, e["view"])
        rows.append([count(n), num(sah["build_s"]), num(mort["build_s"]) if mort else "-", num(sah["bvh_mib"]), num(e["build_s"])])
    return table(["segments", "SAH build s", "Morton build s", "MiB", "Embree build s"], rows)


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    ap.add_argument("--brute", action="store_true", help="also the JAX brute force on 16,384 rays per view")
    args = ap.parse_args()
    main(seed=args.seed, quick=args.quick, brute=args.brute, out=out_path(args, "scale_bench"))
