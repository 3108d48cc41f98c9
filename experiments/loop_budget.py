"""The GL driver's loop budget and `trace_gl(accel="none")` (issue 10).

Mesa llvmpipe ends every loop of a shader invocation once 65,535 loop rounds have run in
that invocation (docs/kernel.md), so one loop over every piece per ray silently stops
after a few hundred pieces. trace.comp's probe (`loop_budget_left`) reports it; this script
measures, on a 2,000-segment furball (64x64 close view):
1. the hit fraction of one dispatch over all pieces (what `trace_gl(accel="none")` ran as
   a single loop) against the piece ranges `trace_gl` dispatches now, the BVH path and
   `tubejax.trace`;
2. per GLSL method at its default iterations, the largest piece range one dispatch of
   every 4th of those rays holds within the budget (bisection over the range size, the
   probe deciding), the figure
   `tubejax.gl._compute.PIECE_CHUNK` is chosen under.

    python experiments/loop_budget.py [--json PATH]
"""

from __future__ import annotations

import argparse

import numpy as np

from _common import metadata, write_json


def main(argv=None):
    from tubejax import datasets, orbit_camera, trace
    from tubejax.gl import _compute, default_context, trace_gl
    from tubejax.gl._buffers import pack_nodes, pack_segments
    from tubejax.methods import GLSL_METHODS, get_method, glsl_method_defines

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="output path (default experiments/out/loop_budget.json)")
    args = ap.parse_args(argv)
    tubes = datasets.furball(n_tubes=12, n_segments=2000, seed=1)
    cam = orbit_camera(tubes, angle=20, view="close", width=64, height=64)
    o, d = (np.asarray(a, np.float32) for a in cam.rays())
    ctx = default_context()
    renderer = ctx.info["GL_RENDERER"]
    bufs = [ctx.buffer(pack_nodes(tubes).tobytes()), ctx.buffer(pack_segments(tubes).tobytes())]
    for k, b in enumerate(bufs):
        b.bind_to_storage_buffer(k)

    def one_dispatch(name, end, o=o, d=d):
        """`(records, spent)` of one trace.comp dispatch of the rays over the pieces [0, end)."""
        m = get_method(name)
        u = {"u_num_segments": tubes.num_segments, "u_iterations": m.default_iterations, "u_near": float(cam.near), "u_has_color": False, "u_budget_probe": 2, "u_split_constant": 0.5}
        shader = _compute.program(ctx, "trace", glsl_method_defines(m), compute_shader="trace.comp")
        return _compute._trace_dispatch(ctx, shader, u, o, d, None, 1 << 16, (0, end))

    whole, spent = one_dispatch("cubic", tubes.num_segments)
    hits = {
        "one dispatch over all pieces": float(np.mean(whole[:, 0, 0] > 0.5)),
        "trace_gl(accel='none')": float(trace_gl(o, d, tubes, near=cam.near, accel="none").hit.mean()),
        "trace_gl(accel='bvh')": float(trace_gl(o, d, tubes, near=cam.near).hit.mean()),
        "tubejax.trace": float(np.mean(trace(o, d, tubes, near=cam.near).hit)),
    }
    print(f"{renderer}; furball {tubes.num_segments} segments, {len(o)} close-view rays, cubic; one dispatch spent the budget: {spent}")
    for k, v in hits.items():
        print(f"  hit fraction, {k}: {v:.2%}")
    largest = {}
    for name in GLSL_METHODS:
        pieces = tubes.num_segments * (1 if name == "cubic" else 2)  # whole segments or the split's halves
        lo, hi = 0, pieces
        sub = dict(o=o[::4], d=d[::4])  # every 4th ray (every 4th column) keeps the search short
        if not one_dispatch(name, pieces, **sub)[1]:
            lo = pieces
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (lo, mid) if one_dispatch(name, mid, **sub)[1] else (mid, hi)
        largest[name] = {"pieces": pieces, "largest_range": lo, "iterations": get_method(name).default_iterations}
        print(f"  {name} ({get_method(name).default_iterations} iterations): largest range within the budget {lo} of {pieces} pieces")
    for b in bufs:
        b.release()
    write_json("loop_budget", {**metadata({"segments": tubes.num_segments, "rays": len(o), "renderer": renderer}, 1), "hit_fraction": hits, "one_dispatch_spent": spent, "largest_range": largest}, args.json)


if __name__ == "__main__":
    main()
