"""Chord capsules in the GLSL traversal (issue 10): the compute-shader frame with and without.

glsl/bvh.glsl tests a leaf piece's chord capsules (`tubejax._bvh.piece_capsules`) after its
bounding sphere; a piece whose capsules the ray misses skips the kernel. This script renders
`datasets.furball(n // 100, n, seed)` (the scale benchmark's scenes) far and close through one
BVH with `ComputeRenderer(capsules=True)` and `(capsules=False)` in one process, checks that
the frames agree (hit masks equal, depth within 1e-5 relative) and times them interleaved,
best of `--repeat` frames each after one warm-up frame (dispatch + glFinish, as
`ComputeRenderer.time_frames`): wall seconds and the process's CPU seconds (llvmpipe's
threads included; less moved by other jobs on a shared machine than wall time). Prints the
load average: the ratio is what counts.

    python experiments/gl_capsules.py [--quick] [--sizes 10000 100000] [--side 512] [--repeat 3] [--out PATH]
"""

from __future__ import annotations

import os
import time

import numpy as np

from _common import metadata, parser, write_json


def main(argv=None):
    from tubejax import datasets, orbit_camera, tube_bvh
    from tubejax.gl import ComputeRenderer, default_context

    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--side", type=int, default=512)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    sizes, side = ([1_000, 10_000], 128) if args.quick else (args.sizes, args.side)
    ctx = default_context()
    renderer = ctx.info["GL_RENDERER"]
    print(f"{renderer}; load average at the start {os.getloadavg()}")
    rows = []
    for n in sizes:
        tubes = datasets.furball(n_tubes=max(1, n // 100), n_segments=n, seed=args.seed)
        bvh = tube_bvh(tubes, dtype=np.float32)
        variants = {c: ComputeRenderer(tubes, ctx=ctx, accel=bvh, capsules=c) for c in (False, True)}
        try:
            for view in ("far", "close"):
                cam = orbit_camera(tubes, view=view, width=side, height=side)
                img = {c: r.render(cam) for c, r in variants.items()}
                both = img[False].hit & img[True].hit
                depth_rel = np.abs(img[True].depth[both] - img[False].depth[both]) / img[False].depth[both]
                for r in variants.values():  # warm-up
                    r.draw(cam)
                    ctx.finish()
                seconds = {c: [] for c in variants}
                cpu = {c: [] for c in variants}
                for _ in range(args.repeat):  # interleaved
                    for c, r in variants.items():
                        t0, c0 = time.perf_counter(), time.process_time()
                        r.draw(cam)
                        ctx.finish()
                        seconds[c].append(time.perf_counter() - t0)
                        cpu[c].append(time.process_time() - c0)
                row = {
                    "segments": n,
                    "view": view,
                    "side": side,
                    "seconds_without": min(seconds[False]),
                    "seconds_with": min(seconds[True]),
                    "cpu_seconds_without": min(cpu[False]),
                    "cpu_seconds_with": min(cpu[True]),
                    "all_seconds": {"without": seconds[False], "with": seconds[True]},
                    "all_cpu_seconds": {"without": cpu[False], "with": cpu[True]},
                    "hit_masks_equal": float(np.mean(img[False].hit == img[True].hit)),
                    "hit_fraction": float(img[True].hit.mean()),
                    "max_depth_rel": float(depth_rel.max(initial=0.0)),
                    "load_average": os.getloadavg()[0],
                }
                row["speedup"] = row["seconds_without"] / row["seconds_with"]
                row["cpu_speedup"] = row["cpu_seconds_without"] / row["cpu_seconds_with"]
                rows.append(row)
                print(
                    f"furball {n:>7,} {view:5s} {side}x{side}: without capsules {row['seconds_without']:.3f} s, with {row['seconds_with']:.3f} s"
                    f" ({row['speedup']:.3f}x); CPU {row['cpu_seconds_without']:.3f} s, {row['cpu_seconds_with']:.3f} s ({row['cpu_speedup']:.3f}x);"
                    f" hit masks equal {row['hit_masks_equal']:.6f}, depth rel <= {row['max_depth_rel']:.1e}, load {row['load_average']:.1f}"
                )
                assert row["hit_masks_equal"] == 1.0 and row["max_depth_rel"] <= 1e-5, "the capsules changed the frame"
        finally:
            for r in variants.values():
                r.release()
    write_json("gl_capsules", {**metadata({"sizes": sizes, "side": side, "repeat": args.repeat, "renderer": renderer}, args.seed), "rows": rows}, args.out)


if __name__ == "__main__":
    main()
