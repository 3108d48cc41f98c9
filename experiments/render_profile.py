"""Profile of the GLSL renderer and the before/after ratio of each cut, in one process.

Variants of `tubejax.gl.TubeRenderer`, each adding one change to the one before:

1. `box`: the paper's pipeline (geometry-shader boxes of 12 triangles, nothing culled);
2. `billboard`: 2-triangle billboards from the compute pass, the box test in the fragment
   shader, no culling, submission order;
3. `+early reject`: skip the ray cast where the box's entry lies behind the depth already
   in the pixel (framebuffer depth fetch);
4. `+front-to-back`: chunks drawn nearest first;
5. `+frustum`: chunks outside the view frustum dropped;
6. `+occlusion`: draw rounds whose depth buffer culls hidden chunks (the default renderer);
7. `+lod 0.5 px`: pieces within half a pixel of their round-cone polyline drawn as cones.

Per scene and view: frame time (wall clock after glFinish, frames interleaved across the
variants, median over an orbit of `frames`), the same with the empty fragment shader
(geometry cost), and per-frame counts from a counting build: proxy fragments, fragments
inside the box, ray casts, hits (all per pixel), chunks drawn; image agreement of each
variant with `box` (mismatched pixels: hit/miss or depth beyond 1e-3 of the distance).

`python experiments/render_profile.py --quick` (furball 1e4 and 1e5 segments at 512x512,
about 10 minutes here); without --quick also the Furball (787,327) at 1920x1080.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import metadata, parser, write_json  # noqa: E402

VARIANTS = {
    "box": dict(proxy="box"),
    "billboard": dict(cull=False, order=False, occlusion=0, early_reject=False),
    "+early reject": dict(cull=False, order=False, occlusion=0, early_reject=True),
    "+front-to-back": dict(cull=False, order=True, occlusion=0, early_reject=True),
    "+frustum": dict(cull=True, order=True, occlusion=0, early_reject=True),
    "+occlusion": dict(),
    "+lod 0.5 px": dict(lod=0.5),
}


def scenes(quick: bool):
    from tubejax import datasets

    out = [("furball 1e4", lambda: datasets.furball(100, 10_000, seed=0), 512, 512), ("furball 1e5", lambda: datasets.furball(1_000, 100_000, seed=0), 512, 512)]
    if not quick:
        out.append(("Furball 787,327", lambda: datasets.furball(*datasets.FURBALL_SIZE), 1920, 1080))
    return out


def mismatch(a, b) -> float:
    both = a.hit & b.hit
    dd = np.abs(np.where(both, a.depth, 0.0) - np.where(both, b.depth, 0.0))
    return float(np.mean((a.hit != b.hit) | (dd > 1e-3 * np.where(both, b.depth, 1.0))))


def profile_view(tubes, view, width, height, frames, box_frames, log=print) -> dict:
    from tubejax import orbit_camera
    from tubejax.gl import TubeRenderer, default_context

    ctx = default_context()
    cams = [orbit_camera(tubes, angle=360.0 * k / frames, view=view, width=width, height=height) for k in range(frames)]
    rows = {}
    ref = None
    for name, opts in VARIANTS.items():  # counts and images first (a counting build)
        r = TubeRenderer(tubes, ctx=ctx, count_fragments=True, **opts)
        img = r.render(cams[0])
        st = dict(r.last_stats)
        r.release()
        ref = img if ref is None else ref
        px = width * height
        f = st.pop("fragments")
        rows[name] = {"per_pixel": {"fragments": f[0] / px, "in_box": f[1] / px, "ray_casts": f[2] / px, "hits": f[3] / px}, "stats": st, "hit_fraction": float(img.hit.mean()), "mismatch_vs_box": mismatch(img, ref)}
    rend = {name: TubeRenderer(tubes, ctx=ctx, **opts) for name, opts in VARIANTS.items()}
    shade = {n: [] for n in rend}
    empty = {n: [] for n in rend}
    small = dataclasses.replace(cams[0], width=max(8, width // 16), height=max(8, height // 16))
    for k, cam in enumerate([small, *cams]):  # the first frame (small) builds llvmpipe's shader variants
        for name, r in rend.items():
            if name == "box" and k > box_frames:
                continue
            for mode, store in (("shade", shade), ("empty", empty)):
                t0 = time.perf_counter()
                r.frame(cam, mode=mode)
                default_context().finish()
                if k:
                    store[name].append(1e3 * (time.perf_counter() - t0))
    for r in rend.values():
        r.release()
    prev = None
    for name in VARIANTS:
        row = rows[name]
        row["shade_ms"], row["empty_ms"] = float(np.median(shade[name])), float(np.median(empty[name]))
        row["frame_ms"], row["empty_frame_ms"] = shade[name], empty[name]
        row["speedup_vs_previous"] = None if prev is None else rows[prev]["shade_ms"] / row["shade_ms"]
        row["speedup_vs_box"] = rows["box"]["shade_ms"] / row["shade_ms"]
        prev = name
    log(f"  {view} {width}x{height}: {'variant':16s} {'ms':>8s} {'empty ms':>8s} {'x prev':>6s} {'x box':>6s} {'frag/px':>7s} {'box/px':>6s} {'casts/px':>8s} {'hits/px':>7s} {'chunks':>11s} {'mismatch':>8s}")
    for name, row in rows.items():
        pp, st = row["per_pixel"], row["stats"]
        ch = f"{st.get('drawn', '-')}/{st.get('chunks', '-')}"
        sp = "" if row["speedup_vs_previous"] is None else f"{row['speedup_vs_previous']:.2f}"
        log(f"  {'':{len(view) + len(str(width)) + len(str(height)) + 3}s} {name:16s} {row['shade_ms']:8.0f} {row['empty_ms']:8.0f} {sp:>6s} {row['speedup_vs_box']:6.2f} {pp['fragments']:7.2f} {pp['in_box']:6.2f} {pp['ray_casts']:8.2f} {pp['hits']:7.2f} {ch:>11s} {row['mismatch_vs_box']:8.2%}")
    return rows


def main(*, quick: bool, seed: int, frames: int, box_frames: int, out=None, log=print) -> dict:
    import os

    from tubejax.gl import default_context

    ctx = default_context()
    log(f"GL: {ctx.info['GL_RENDERER']}; {frames} frames per orbit; load average {os.getloadavg()[0]:.1f}")
    payload = metadata({"quick": quick, "frames": frames, "box_frames": box_frames, "variants": {k: v for k, v in VARIANTS.items()}}, seed)
    payload["gl_renderer"] = ctx.info["GL_RENDERER"]
    payload["scenes"] = {}
    for name, make, w, h in scenes(quick):
        tubes = make()
        log(f"{name}: {tubes.num_segments} segments")
        payload["scenes"][name] = {"segments": tubes.num_segments, "views": {v: profile_view(tubes, v, w, h, frames, box_frames, log) for v in ("far", "close")}}
        write_json("render_profile_quick" if quick else "render_profile", payload, out)
    payload["load_average_end"] = os.getloadavg()[0]
    path = write_json("render_profile_quick" if quick else "render_profile", payload, out)
    log(f"wrote {path}")
    return payload


def occlusion_threshold(frames: int = 3, log=print) -> dict:
    """Furball 1e4 at 1920x1080: the box pipeline, billboards with occlusion rounds whatever
    the chunk count, and the default (no round below OCCLUSION_MIN_CHUNKS), interleaved."""
    from tubejax import datasets, orbit_camera
    from tubejax.gl import TubeRenderer, default_context

    tubes = datasets.furball(100, 10_000, seed=0)
    rend = {"box": TubeRenderer(tubes, proxy="box"), "billboard, rounds always": TubeRenderer(tubes, occlusion_min_chunks=0), "billboard, default": TubeRenderer(tubes)}
    out = {}
    for view in ("far", "close"):
        cams = [orbit_camera(tubes, view=view, angle=360.0 * k / frames, width=1920, height=1080) for k in range(frames)]
        small = dataclasses.replace(cams[0], width=120, height=68)
        ms = {k: [] for k in rend}
        for r in rend.values():
            r.frame(small)
        for cam in cams:
            for k, r in rend.items():
                t0 = time.perf_counter()
                r.frame(cam)
                default_context().finish()
                ms[k].append(1e3 * (time.perf_counter() - t0))
        base = float(np.median(ms["box"]))
        out[view] = {k: {"frame_ms": v, "median_ms": float(np.median(v)), "speedup_vs_box": base / float(np.median(v))} for k, v in ms.items()}
        for k, v in out[view].items():
            log(f"{view} {k}: {v['median_ms']:.0f} ms, x box {v['speedup_vs_box']:.2f}")
    return out


if __name__ == "__main__":
    ap = parser(__doc__)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--box-frames", type=int, default=3, help="frames for the (slow) box pipeline")
    ap.add_argument("--occlusion-threshold", action="store_true", help="only the check of OCCLUSION_MIN_CHUNKS (furball 1e4, 1080p)")
    a = ap.parse_args()
    if a.occlusion_threshold:
        write_json("render_profile_threshold", {**metadata({"frames": a.frames}, a.seed), "views": occlusion_threshold(a.frames)}, a.out)
    else:
        main(quick=a.quick, seed=a.seed, frames=a.frames, box_frames=a.box_frames, out=a.out)
