"""The paper's render benchmark (Sect. 4, Fig. 5) on this machine, plus the scaling study.

Protocol: 1920x1080, 45 degree vertical field of view, an orbit of `frames` frames around the
set's centre at the "far" distance (the bounding sphere fits the view) and the "close" one
(1/3 of it), `tubejax.orbit_camera`. Datasets of the paper's sizes (`DATASETS`). Per dataset
and view, interleaved frame by frame in one process and one GL context:

- `glsl cubic`, `glsl bisection`: the ray caster (`tubejax.gl.TubeRenderer`, billboard
  proxies with culling; the default method and the paper's split scheme);
- `glsl cubic empty`: the same draw with an empty fragment shader (geometry cost);
- `glsl cubic box`: the paper's own pipeline (geometry shader boxes, nothing culled), the
  "before" of every optimisation; only up to `--box-max` segments (minutes a frame beyond);
- `tessellation`: swept-circle rings drawn as a static indexed mesh (experiments/_tessellation.py;
  level per view in the paper's range, its triangle count reported);
- `embree`: Embree 4 ROUND_HERMITE curves on the same cameras through the C driver
  (experiments/_embree_render.c, all cores by OpenMP); BVH build time apart.

Frame time: wall clock around draw + glFinish (llvmpipe runs the GL on the CPU; the billboard
renderer's host culling is part of its frame), and the GL time-elapsed query where the driver
has one (`query_ms`). Per renderer: median, min, max and quartiles over the frames, rays/s
(pixels / time), the hit mask's agreement with Embree's on the first frame.

Scaling (`--scaling`): furballs of 1e3 .. 787,327 segments, 1080p far and close, the same
renderers: time per frame against segment count (paper_figs/scaling.png).

Run: `python experiments/render_bench.py --quick` (1 frame per orbit after a small warm-up
frame; about half an hour on this shared 2-core CPU, minutes on a GPU);
`--frames 1000` for the paper's orbit. `--from-json F` redraws the figures from a JSON.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import DATA, FIGS, metadata, parser, save_figure, write_json  # noqa: E402
from _docs import block, count, load_range, num, table  # noqa: E402

WIDTH, HEIGHT, FOV = 1920, 1080, 45.0
VIEWS = ("far", "close")


def hotroom_like(seed: int = 0):
    """HotRoom-like: 722 random-walk tubes, 30,948 segments, radius 1.2x the step (segments
    shorter than their radius, as the paper describes HotRoom: heavy overdraw)."""
    from tubejax import Tubes, datasets

    t = datasets.furball(722, 30_948, seed=seed)
    k = 1.2 * 2.5 / 0.25
    return Tubes(position=t.position, radius=t.radius * k, tangent=t.tangent, radius_tangent=t.radius_tangent * k, segments=t.segments, color=t.color, color_tangent=t.color_tangent)


def _datasets():
    from tubejax import datasets

    return {
        "Fibers-like": lambda: datasets.bundle(241, 3_530, seed=1),
        "HotRoom-like": hotroom_like,
        "Bundle": lambda: datasets.bundle(*datasets.BUNDLE_SIZE),
        "Furball": lambda: datasets.furball(*datasets.FURBALL_SIZE),
    }


#: Selectable with --sets, not part of the paper's list (the issue's 100,000-segment case).
EXTRA = {"furball-1e5": lambda: scaling_set(100_000)}

SCALING = (1_000, 10_000, 100_000, 787_327)


def scaling_set(n: int):
    from tubejax import datasets

    return datasets.furball(*datasets.FURBALL_SIZE) if n == datasets.FURBALL_SIZE[1] else datasets.furball(max(1, n // 100), n, seed=0)


def _stats(ms) -> dict:
    ms = np.asarray(ms, np.float64)
    q1, med, q3 = np.percentile(ms, [25, 50, 75])
    return {"frame_ms": ms.tolist(), "median_ms": float(med), "min_ms": float(ms.min()), "max_ms": float(ms.max()), "q1_ms": float(q1), "q3_ms": float(q3)}


class _GL:
    """A GL renderer timed per frame: wall time after glFinish, and the time-elapsed query."""

    def __init__(self, draw, ctx, hit_of=None):
        self.draw, self.ctx, self.hit_of = draw, ctx, hit_of
        try:
            self.query = ctx.query(time=True)
        except Exception:  # noqa: BLE001 - a driver without timer queries
            self.query = None

    def frame(self, cam):
        t0 = time.perf_counter()
        if self.query is not None:
            with self.query:
                self.draw(cam)
        else:
            self.draw(cam)
        self.ctx.finish()
        wall = time.perf_counter() - t0
        return wall, (self.query.elapsed * 1e-9 if self.query is not None else None)


def run_view(tubes, view: str, frames: int, *, box_max: int, methods=("cubic", "bisection"), width=WIDTH, height=HEIGHT, embree_threads=0, log=print) -> dict:
    """Every renderer on one dataset and view, interleaved frame by frame."""
    from _embree import FrameTracer
    from _tessellation import GLTessellation, level_for_view

    from tubejax import orbit_camera
    from tubejax.gl import TubeRenderer, default_context

    ctx = default_context()
    cams = [orbit_camera(tubes, angle=360.0 * k / max(frames, 1), view=view, width=width, height=height, fov_y=FOV) for k in range(frames)]
    out = {"view": view, "frames": frames, "renderers": {}}
    rend, setup = {}, {}
    for m in methods:
        t0 = time.perf_counter()
        r = TubeRenderer(tubes, ctx=ctx, method=m)
        setup[f"glsl {m}"] = time.perf_counter() - t0
        rend[f"glsl {m}"] = (_GL(lambda c, r=r: r.frame(c), ctx), r)
        if m == methods[0]:
            rend[f"glsl {m} empty"] = (_GL(lambda c, r=r: r.frame(c, mode="empty"), ctx), r)
    if tubes.num_segments <= box_max:
        rb = TubeRenderer(tubes, ctx=ctx, method=methods[0], proxy="box")
        rend[f"glsl {methods[0]} box"] = (_GL(lambda c: rb.frame(c), ctx), rb)
    level = level_for_view(tubes, cams[0])
    t0 = time.perf_counter()
    tess = GLTessellation(tubes, *level, ctx=ctx)
    setup["tessellation"] = time.perf_counter() - t0
    rend["tessellation"] = (_GL(tess.draw, ctx), tess)
    emb = FrameTracer(tubes, threads=embree_threads)
    setup["embree"] = emb.build_seconds
    times = {k: [] for k in [*rend, "embree"]}
    queries = {k: [] for k in rend}
    first = {}
    # Warm-up: frame 0 at 1/16 of the size (llvmpipe builds its shader variants at the first
    # draw; their key does not depend on the size), then the orbit.
    small = dataclasses.replace(cams[0], width=max(8, width // 16), height=max(8, height // 16))
    for k, cam in enumerate([small, *cams]):
        for name, (timer, r) in rend.items():
            wall, q = timer.frame(cam)
            if k:
                times[name].append(1e3 * wall)
                queries[name].append(None if q is None else 1e3 * q)
            if k == 1 and name.startswith("glsl") and not name.endswith("empty"):
                first[name] = r.read_image().hit
        sec, dist = emb.frame(cam)
        if k:
            times["embree"].append(1e3 * sec)
        if k == 1:
            first["embree"] = np.isfinite(dist)
    # (hit masks of the first orbit frame, read back after the timing loop's draw: below)
    pixels = width * height
    for name, ms in times.items():
        row = _stats(ms)
        row["rays_per_second"] = pixels / (row["median_ms"] * 1e-3)
        if name in queries and all(q is not None for q in queries[name]):
            row["query_median_ms"] = float(np.median(queries[name]))
        if name in first and name != "embree":
            row["hit_mask_agreement_with_embree"] = float(np.mean(first[name] == first["embree"]))
        if name in setup:
            row["setup_s"] = setup[name]
        out["renderers"][name] = row
    out["renderers"]["tessellation"].update(ring_vertices=level[0], intervals=level[1], triangles=tess.triangles)
    out["renderers"]["embree"]["build_s"] = emb.build_seconds
    out["hit_fraction"] = float(first["embree"].mean())
    if f"glsl {methods[0]}" in rend:
        out["renderers"][f"glsl {methods[0]}"]["last_stats"] = {k: v for k, v in rend[f"glsl {methods[0]}"][1].last_stats.items()}
    base = out["renderers"][f"glsl {methods[0]}"]["median_ms"]
    for name, row in out["renderers"].items():
        row["ratio_to_glsl"] = row["median_ms"] / base
    log(f"  {view}: " + ", ".join(f"{n} {r['median_ms']:.0f} ms" for n, r in out["renderers"].items()) + f" (tessellation {level[0]}x{level[1]}, {tess.triangles / 1e6:.2f}M triangles)")
    for r in {id(r): r for _, r in rend.values()}.values():  # the empty-shader row shares its renderer
        r.release()
    emb.release()
    return out


def record_name(quick: bool, sets, size) -> str:
    """The JSON's name: `render_bench[_quick]`, plus the sets and frame size where they are
    not the protocol's (so each configuration has its own result of record)."""
    name = "render_bench_quick" if quick else "render_bench"
    if sets:
        name += "_" + "_".join(sets)
    if tuple(size) != (WIDTH, HEIGHT):
        name += f"_{size[0]}x{size[1]}"
    return name


def main(*, quick: bool, seed: int, frames: int | None, scaling: bool, sets, box_max: int, out=None, figs=None, size=(WIDTH, HEIGHT), log=print) -> dict:
    import os

    from tubejax.gl import default_context

    frames = frames or (1 if quick else 16)
    ctx = default_context()
    width, height = size
    log(f"GL: {ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']}); {width}x{height}, {frames} frames per orbit")
    payload = metadata({"quick": quick, "frames": frames, "width": width, "height": height, "fov": FOV, "box_max": box_max, "scaling": scaling}, seed)
    payload["gl_renderer"] = ctx.info["GL_RENDERER"]
    payload["load_average_start"] = os.getloadavg()
    name = record_name(quick, sets, size)
    payload["datasets"] = {}
    makers = {**_datasets(), **EXTRA}
    for name in sets or _datasets():
        tubes = makers[name]()
        log(f"{name}: {tubes.num_segments} segments")
        payload["datasets"][name] = {"segments": tubes.num_segments, "views": {v: run_view(tubes, v, frames, box_max=box_max, width=width, height=height, log=log) for v in VIEWS}}
        write_json(name, payload, out)
    if scaling:
        payload["scaling"] = {}
        for n in SCALING:
            if n == 787_327 and "Furball" in payload["datasets"]:  # the same set: reuse its run
                payload["scaling"][str(n)] = payload["datasets"]["Furball"]["views"]
                continue
            tubes = scaling_set(n)
            log(f"scaling: furball {tubes.num_segments} segments")
            payload["scaling"][str(tubes.num_segments)] = {v: run_view(tubes, v, frames, box_max=box_max, methods=("cubic",), width=width, height=height, log=log) for v in VIEWS}
            write_json(name, payload, out)
    payload["load_average_end"] = os.getloadavg()
    path = write_json(name, payload, out)
    log(f"wrote {path}")
    figures(payload, figs)
    return payload


def _table(payload: dict, runs: dict) -> str:
    """The markdown table of `runs` ({label: (segments, views)}) of one payload."""
    cols = ["glsl cubic", "glsl cubic empty", "glsl bisection", "glsl cubic box", "tessellation", "embree"]
    rows = []
    for label, (segments, views) in runs.items():
        for view in VIEWS:
            r = views[view]["renderers"]
            ms = [count(round(r[c]["median_ms"])) if c in r else "-" for c in cols]
            tess, gl, emb = r["tessellation"], r["glsl cubic"], r["embree"]
            rows.append([label, count(segments), view, *ms, f"{tess['ring_vertices']}x{tess['intervals']}, {tess['triangles'] / 1e6:.2f}M", num(gl["median_ms"] / tess["median_ms"]),
                         f"{emb['median_ms'] / gl['median_ms']:.3f}", f"{100 * gl['hit_mask_agreement_with_embree']:.4f}%"])
    head = ["dataset", "segments", "view", *(f"{c} ms" for c in cols), "tessellation level, triangles", "ray casting / tessellation", "GLSL / Embree (rays/s)", "hit mask = Embree's"]
    return table(head, rows)


@block("furball_1e5_512", data="render_bench_quick_furball-1e5_512x512")
def doc_furball_1e5(payload: dict) -> str:
    """The issue's 100,000-segment case at 512x512."""
    runs = {f"{k} ({payload['config']['width']}x{payload['config']['height']})": (v["segments"], v["views"]) for k, v in payload["datasets"].items()}
    box = []
    for v in payload["datasets"].values():
        for view in VIEWS:
            r = v["views"][view]["renderers"]
            if "glsl cubic box" in r:
                box.append(f"{r['glsl cubic box']['median_ms'] / r['glsl cubic']['median_ms']:.2f}x {view}")
    tail = f"\n\nThe default (billboard) renderer against the paper's box pipeline in this run: {', '.join(box)} faster." if box else ""
    return f"`{payload['command']}`, {payload['config']['frames']} frame(s) per orbit, load average {load_range(payload)}:\n\n" + _table(payload, runs) + tail


@block("protocol", data="render_bench_quick")
def doc_protocol(payload: dict) -> str:
    """The paper's datasets at the protocol's size, every renderer."""
    runs = {k: (v["segments"], v["views"]) for k, v in payload["datasets"].items()}
    return f"`{payload['command']}`, {payload['config']['width']}x{payload['config']['height']}, {payload['config']['frames']} frame(s) per orbit, load average {load_range(payload)}:\n\n" + _table(payload, runs)


@block("scaling", data="render_bench_quick")
def doc_scaling(payload: dict) -> str:
    """Furballs of growing size, the same renderers (ray caster: the default method only)."""
    runs = {f"furball {int(n):,}": (int(n), views) for n, views in sorted(payload.get("scaling", {}).items(), key=lambda kv: int(kv[0]))}
    return _table(payload, runs) if runs else "(no scaling run in this result)"


@block("acceptance", data="render_bench_quick")
def doc_acceptance(payload: dict) -> str:
    """Issue 10's rendering figures from the protocol run; each row's goal is checked on
    the measured value, not on its rounded text."""

    def yes(ok):
        return "yes" if ok else "no"

    rows = []
    fur = payload["datasets"].get("Furball")
    if fur:
        r = fur["views"]["far"]["renderers"]
        ratio = r["embree"]["median_ms"] / r["glsl cubic"]["median_ms"]
        rows.append(["GLSL / Embree rays/s, Furball, far", ">= 1.0", f"{ratio:.3f}", yes(ratio >= 1.0)])
        for view in VIEWS:
            r = fur["views"][view]["renderers"]
            ratio = r["glsl cubic"]["median_ms"] / r["tessellation"]["median_ms"]
            rows.append([f"ray casting / tessellation, Furball, {view}", "<= 0.3", num(ratio), yes(ratio <= 0.3)])
    sc = payload.get("scaling", {})
    big = max((int(n) for n in sc), default=0)
    if "10000" in sc and big > 10_000:
        for view in VIEWS:
            grow = {rn: sc[str(big)][view]["renderers"][rn]["median_ms"] / sc["10000"][view]["renderers"][rn]["median_ms"] for rn in ("glsl cubic", "embree", "tessellation")}
            reached = yes(grow["glsl cubic"] <= 3) if view == "far" else "-"  # the goal is the ray caster's, in the far view
            rows.append([f"frame time, 10,000 -> {big:,} segments, {view}", "<= 3x (far)", ", ".join(f"{k} {v:.1f}x" for k, v in grow.items()), reached])
    return table(["figure (issue 10)", "wanted", "this run", "reached"], rows)


COLOURS = {"glsl cubic": "C0", "glsl bisection": "C2", "glsl cubic box": "C7", "tessellation": "C1", "embree": "C3"}


def figures(payload: dict, figs=None) -> None:
    """render_times.png (Fig. 5 style) and scaling.png from the JSON, into `figs`
    (default paper_figs/)."""
    figs = Path(figs) if figs else FIGS
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = payload["datasets"]
    if sets:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True)
        names = [n for n in COLOURS]
        for ax, view in zip(axes, VIEWS):
            x = np.arange(len(sets))
            wbar = 0.8 / len(names)
            for j, rn in enumerate(names):
                vals = [sets[d]["views"][view]["renderers"].get(rn, {}).get("median_ms", np.nan) for d in sets]
                lo = [sets[d]["views"][view]["renderers"].get(rn, {}).get("min_ms", np.nan) for d in sets]
                hi = [sets[d]["views"][view]["renderers"].get(rn, {}).get("max_ms", np.nan) for d in sets]
                pos = x - 0.4 + wbar * (j + 0.5)
                ax.bar(pos, vals, wbar, color=COLOURS[rn], label=rn, yerr=[np.subtract(vals, lo), np.subtract(hi, vals)], capsize=2)
                if rn == "glsl cubic":
                    empty = [sets[d]["views"][view]["renderers"].get("glsl cubic empty", {}).get("median_ms", np.nan) for d in sets]
                    ax.bar(pos, empty, wbar, fill=False, hatch="///", edgecolor="k", lw=0, label="glsl cubic, empty fragment shader" if view == "far" else None)
            for k, d in enumerate(sets):
                tr = sets[d]["views"][view]["renderers"]["tessellation"]
                ax.annotate(f"{tr['triangles'] / 1e6:.1f}M tri\n({tr['ring_vertices']}x{tr['intervals']})", (x[k], 1), xycoords=("data", "axes fraction"), xytext=(0, -4), textcoords="offset points", ha="center", va="top", fontsize=7)
            ax.set_yscale("log")
            ax.set_xticks(x, [f"{d}\n{sets[d]['segments']:,} seg" for d in sets], fontsize=8)
            ax.set_title(f"{view} view, {payload['config']['width']}x{payload['config']['height']}")
            ax.grid(axis="y", alpha=0.3)
        axes[0].set_ylabel("ms per frame (median; bars: min..max)")
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
        fig.suptitle(f"Render time per frame ({payload.get('gl_renderer', '?')}; {payload['config']['frames']} frame(s) per orbit; labels: tessellation triangles and level)", fontsize=10)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        save_figure(fig, figs / "render_times.png")
    sc = payload.get("scaling")
    if sc:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
        ns = sorted(sc, key=int)
        for ax, view in zip(axes, VIEWS):
            for rn in ("glsl cubic", "glsl cubic empty", "glsl cubic box", "tessellation", "embree"):
                pts = [(int(n), sc[n][view]["renderers"][rn]["median_ms"]) for n in ns if rn in sc[n][view]["renderers"]]
                if pts:
                    a = np.array(pts)
                    ax.loglog(a[:, 0], a[:, 1], "o-" if "empty" not in rn else "o--", color=COLOURS.get(rn, "C0"), label=rn)
            ax.set_xlabel("segments (furball)")
            ax.set_title(f"{view} view")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].set_ylabel("ms per frame (median)")
        axes[0].legend(fontsize=8)
        fig.suptitle(f"Time per frame against segment count, {payload['config']['width']}x{payload['config']['height']} ({payload.get('gl_renderer', '?')})", fontsize=10)
        fig.tight_layout()
        save_figure(fig, figs / "scaling.png")


def cli(argv=None) -> int:
    ap = parser(__doc__, record=True)
    ap.add_argument("--frames", type=int, default=None, help="frames per orbit (default 2 quick, 16 otherwise; the paper: 1000)")
    ap.add_argument("--scaling", action="store_true", help="also the furball scaling study (1e3 .. 787,327 segments)")
    ap.add_argument("--sets", default=None, help="comma-separated datasets (default all: " + ", ".join(_datasets()) + ")")
    ap.add_argument("--box-max", type=int, default=20_000, help="time the paper's box pipeline up to this many segments (it takes minutes a frame on llvmpipe beyond)")
    ap.add_argument("--from-json", default=None, help="only redraw the figures from this JSON")
    ap.add_argument("--figs", default=None, help="folder for the figures (default paper_figs/)")
    ap.add_argument("--size", type=int, nargs=2, default=(WIDTH, HEIGHT), metavar=("W", "H"), help="frame size (default the paper's 1920 1080)")
    args = ap.parse_args(argv)
    if args.from_json:
        import json

        figures(json.loads(Path(args.from_json).read_text()), args.figs)
        return 0
    sets = None
    if args.sets:
        sets = [s.strip() for s in args.sets.split(",") if s.strip()]
        unknown = [s for s in sets if s not in {**_datasets(), **EXTRA}]
        if unknown:
            ap.error(f"unknown dataset(s) {unknown}; choose from {list(_datasets()) + list(EXTRA)}")
    if args.record:
        if args.out:
            ap.error("--record writes docs/data/<name>.json; drop --out")
        args.out = DATA / f"{record_name(args.quick, sets, args.size)}.json"
    figs = args.figs
    if figs is None and (sets or tuple(args.size) != (WIDTH, HEIGHT)):
        figs = Path(__file__).resolve().parent / "out" / "figs"  # paper_figs/ shows the protocol's run only
    main(quick=args.quick, seed=args.seed, frames=args.frames, scaling=args.scaling, sets=sets, box_max=args.box_max, out=args.out, figs=figs, size=tuple(args.size))
    return 0


if __name__ == "__main__":
    raise SystemExit(cli())
