"""No more work than the pixel needs: adaptive iteration counts on rendered images.

Renders datasets (the three helices, a 3000-segment bundle) at the paper's far and close
views (256 x 256, and the centre tile of the paper's 1920 x 1080 close view, which has its
pixel angle) with the JAX kernels (float32), once per fixed iteration count and once per
adaptive variant of `tubejax.methods.adaptive_iterations` (halvings so the parameter
bracket maps to < `fraction` of a pixel; fewest halvings; optional normal tolerance), and
compares each with the 30-iteration render of the same method:
- iterations per fragment (a ray / piece pair that passes the bounding-sphere test, what
  a rasterised box would shade): the adaptive mean against a fixed 10 and against the
  smallest fixed count whose image is at least as accurate in all three errors below;
- image error, pixels on the same surface: the surface displacement (depth error times
  |n.d|, in pixel footprints depth * pixel angle), the raw depth error and the max colour
  difference in 8-bit levels; pixels whose coverage changed (hit / miss or another tube in
  front): how far the pixel's ray passes from the nearer silhouette of the two pieces
  involved, in pixel footprints, the silhouette shift the bound is about.

Why vmap saves nothing, and the fix: the kernels loop with `fori_loop(0, iterations)`;
under `vmap` with a per-pair count that becomes one `while_loop` that runs until the
*largest* count in the batch, every lane computing and then masking (`select`) its carry.
A batch of a frame's candidates nearly always holds a pair that needs the maximum, so the
adaptive render costs the maximum, plus the masking. `evaluate_grouped` is the fix
(`tubejax.methods.group_by_count`): the pairs of each count run in batches of their own
with that count as a scalar loop bound, so the loop trips are the sum of the counts. On a GPU the GLSL twin loops per fragment;
fragments of one box share a warp and have nearly the same count, so the per-fragment
loop saves work there without sorting.

The renders use their own candidate list (bounding spheres of `tubejax._trace`, the
nearest entry per pixel); the fixed-10 helices image is checked against `tubejax.trace`.

    python experiments/adaptive_iterations.py [--quick]
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments._common import FIGS, metadata, out_path, parser, save_figure, write_json  # noqa: E402

FIXED = (4, 5, 6, 7, 8, 10, 12, 30)
BATCH = 8192
VIEWS = ("far", "close", "close-1080p")


def pieces(tubes, control_points):
    """Sub-segments of the split (3 control points) or whole cubic segments (4)."""
    from tubejax import SPLIT_CONSTANT, split
    from tubejax.methods.cubic import segment_pieces

    return split(tubes, SPLIT_CONSTANT) if control_points == 3 else segment_pieces(tubes)


def candidates(o, d, subs, near, chunk=1024):
    """(ray, piece) index pairs whose ray passes the piece's bounding sphere (as `trace`)."""
    import jax
    import jax.numpy as jnp

    from tubejax.kernel import bounding_spheres, may_hit

    centre, rad = bounding_spheres(subs)
    mask_fn = jax.jit(lambda o, d: may_hit(o, d, centre, rad, near))
    rays, subs_i = [], []
    for s0 in range(0, o.shape[0], chunk):
        m = np.asarray(mask_fn(jnp.asarray(o[s0 : s0 + chunk]), jnp.asarray(d[s0 : s0 + chunk])))
        r, s = np.nonzero(m)
        rays.append(r + s0)
        subs_i.append(s)
    return np.concatenate(rays).astype(np.int32), np.concatenate(subs_i).astype(np.int32)


@functools.lru_cache(maxsize=None)
def _kernel(kernel, batched: bool):
    """jit: gather a batch of pairs and run the kernel; iterations scalar or per pair."""
    import jax

    def run(o, d, control, radius, color, ri, si, its, near):
        f = lambda ri, si, it: kernel(o[ri], d[ri], control[si], radius[si], color[si], iterations=it, near=near)  # noqa: E731
        return jax.vmap(f, in_axes=(0, 0, 0 if batched else None))(ri, si, its)

    return jax.jit(run)


#: Adaptive variants: pixel fraction, fewest halvings (None: the method's default,
#: `min_iterations_for`: 6, cubic 7), optional normal tolerance (radians).
VARIANTS = (
    {"fraction": 0.5, "min_iterations": 4},
    {"fraction": 0.5, "min_iterations": None},
    {"fraction": 0.25, "min_iterations": None},
    {"fraction": 0.5, "min_iterations": None, "normal_tolerance": 0.01},
)


def variant_name(v):
    low = "min default" if v["min_iterations"] is None else f"min{v['min_iterations']}"
    return f"{v['fraction']:g}px {low}" + (f" normal {v['normal_tolerance']:g}rad" if v.get("normal_tolerance") else "")


@functools.lru_cache(maxsize=None)
def _counts_fn(pixel_angle, fraction, min_iterations, normal_tolerance):
    import jax

    from tubejax.methods import adaptive_iterations

    return jax.jit(jax.vmap(lambda o, c, r: adaptive_iterations(o, c, r, pixel_angle, fraction, min_iterations, 30, normal_tolerance)))


def adaptive_counts(o, subs, ri, si, pixel_angle, variant):
    """The adaptive count of each candidate pair (int32)."""
    import jax.numpy as jnp

    fn = _counts_fn(float(pixel_angle), float(variant["fraction"]), int(variant["min_iterations"]), variant.get("normal_tolerance"))
    out = []
    for s0 in range(0, ri.size, BATCH):
        r, s = ri[s0 : s0 + BATCH], si[s0 : s0 + BATCH]
        out.append(np.asarray(fn(jnp.asarray(o[r]), subs.control[s], subs.control_radius[s])))
    return np.concatenate(out)


def evaluate(method, o, d, subs, near, ri, si, iterations, pairs=None, repeat=1):
    """Kernel on candidate pairs (all, or the indices `pairs`) in batches of `BATCH`
    (padded); `iterations` an int (a scalar loop count) or one count per pair (a batched
    loop: under vmap it runs to the batch's largest count). Returns per-pair (hit, distance,
    normal, color), the seconds of the kernel calls and the loop trips run (sum over
    batches of size x count, the largest for batched counts); seconds: best of `repeat`."""
    import jax.numpy as jnp

    batched = not np.isscalar(iterations)
    fn = _kernel(method.intersect, batched)
    pairs = np.arange(ri.size) if pairs is None else pairs
    n = pairs.size
    idx = np.concatenate([pairs, np.repeat(pairs[-1:], -n % BATCH)])
    its_all = np.asarray(iterations, np.int32)
    dev = [jnp.asarray(a) for a in (o, d)] + [subs.control, subs.control_radius, subs.control_color]
    nr = jnp.asarray(near, o.dtype)
    outs, seconds, trips = [], 0.0, 0
    for s0 in range(0, idx.size, BATCH):
        b = idx[s0 : s0 + BATCH]
        its = jnp.asarray(its_all[b]) if batched else jnp.int32(iterations)
        args = (*dev, jnp.asarray(ri[b]), jnp.asarray(si[b]), its, nr)
        if s0 == 0:  # compile (or warm up) outside the timing
            fn(*args).distance.block_until_ready()
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            h = fn(*args)
            h.distance.block_until_ready()
            best = min(best, time.perf_counter() - t0)
        seconds += best
        trips += BATCH * (int(its_all[b].max()) if batched else int(iterations))
        outs.append([np.asarray(x) for x in (h.hit, h.distance, h.normal, h.color)])
    res = tuple(np.concatenate([x[k] for x in outs])[:n] for k in range(4))
    return res, seconds, trips


def evaluate_grouped(method, o, d, subs, near, ri, si, counts, repeat=1):
    """The fix for vmap (`tubejax.methods.group_by_count`): the pairs of each count in
    batches of their own, each with that count as a scalar loop bound, so the work is the
    sum of the counts (plus padding). Seconds and trips summed over the counts."""
    from tubejax.methods import group_by_count

    cost = []

    def run(count, pairs):
        part, sec, tr = evaluate(method, o, d, subs, near, ri, si, count, pairs=pairs, repeat=repeat)
        cost.append((sec, tr))
        return part

    res = group_by_count(counts, run)
    return res, sum(c[0] for c in cost), sum(c[1] for c in cost)


def image(nrays, ri, si, res, d, color_on):
    """Nearest entry per ray: depth (inf on a miss), the piece hit (-1), the Blinn-Phong
    colour (`tubejax.render.shade`) and the normal."""
    from tubejax.render import BACKGROUND, shade

    hit, dist, nrm, col = res
    key = np.where(hit, dist.astype(np.float64), np.inf)
    order = np.lexsort((key, ri))
    first = order[np.r_[True, ri[order][1:] != ri[order][:-1]]]
    first = first[np.isfinite(key[first])]
    depth = np.full(nrays, np.inf)
    piece = np.full(nrays, -1)
    normal = np.zeros((nrays, 3))
    albedo = np.full((nrays, 3), 0.8)
    depth[ri[first]] = key[first]
    piece[ri[first]] = si[first]
    normal[ri[first]] = nrm[first]
    if color_on:
        albedo[ri[first]] = col[first]
    hitm = np.isfinite(depth)
    colour = np.where(hitm[:, None], shade(albedo, normal, d.astype(np.float64)), BACKGROUND)
    return depth, piece, colour, normal


def piece_segments(subs):
    """The pieces as Hermite segments (`tubejax.reference.Segments`, float64): a Bezier of
    degree k has end tangents k (b1 - b0) and k (b_k - b_{k-1})."""
    from tubejax.reference import Segments

    b = np.asarray(subs.control, np.float64)
    r = np.asarray(subs.control_radius, np.float64)
    k = b.shape[1] - 1
    segs = Segments(b[:, 0], k * (b[:, 1] - b[:, 0]), b[:, -1], k * (b[:, -1] - b[:, -2]), r[:, 0], k * (r[:, 1] - r[:, 0]), r[:, -1], k * (r[:, -1] - r[:, -2]))
    # Longest stretch of a line inside a piece's tube: its diameter plus the hull's length.
    segs.reach = 2 * np.abs(r).max(axis=1) + np.linalg.norm(np.diff(b, axis=1), axis=-1).sum(axis=1)
    return segs


def signed_distance(points, pieces, segs, chunk=4096):
    """min_t |x - p(t)| - r(t) of point k to piece `pieces[k]` (float64, refined)."""
    from tubejax.reference import tube_distance

    out = [tube_distance(points[s : s + chunk], segs.take(pieces[s : s + chunk]), samples=257) for s in range(0, len(pieces), chunk)]
    return np.concatenate(out) if out else np.zeros(0)


def geometry_error(img, ref, o, d, segs, pixel_angle, samples=17):
    """Per pixel, how far what the pixel shows is from the true geometry (of the method's
    own pieces), in pixel footprints: the larger of (a) how far the hit point lies outside
    the piece it hit and (b) how deep the ray passed through the reference's piece before
    the hit (a missed or shifted silhouette). Both are below the pixel bound if every
    searched parameter is as close as the bound says. Pixels hitting the reference's piece
    within 0.01 footprint of its depth use the first-order value |delta depth| |n.d|."""
    depth, piece, _, _ = img
    rdepth, rpiece, _, rnormal = ref
    o, d = o.astype(np.float64), d.astype(np.float64)
    scale = np.where(np.isfinite(rdepth), rdepth, depth) * pixel_angle
    err = np.zeros(depth.size)
    both = np.isfinite(depth) & np.isfinite(rdepth)
    delta = np.abs(np.where(both, depth, 0.0) - np.where(both, rdepth, 0.0))
    easy = both & (piece == rpiece) & (delta < 0.01 * np.where(both, scale, 1.0))
    err[easy] = delta[easy] * np.abs(np.sum(rnormal[easy] * d[easy], axis=1))
    # (a) hit point outside its piece
    k = np.flatnonzero(np.isfinite(depth) & ~easy)
    if k.size:
        err[k] = np.maximum(err[k], signed_distance(o[k] + depth[k, None] * d[k], piece[k], segs))
    # (b) penetration of the reference's piece before the hit (the ray leaves it within `reach`)
    k = np.flatnonzero(np.isfinite(rdepth) & ~easy & ~(depth <= rdepth))
    if k.size:
        stop = np.minimum(depth[k], rdepth[k] + segs.reach[rpiece[k]])
        s = rdepth[k, None] + np.linspace(0, 1, samples)[None, :] * (stop - rdepth[k])[:, None]
        pts = (o[k, None] + s[..., None] * d[k, None]).reshape(-1, 3)
        sd = signed_distance(pts, np.repeat(rpiece[k], samples), segs).reshape(k.size, samples)
        err[k] = np.maximum(err[k], np.max(-sd, axis=1))
    return err / np.where(np.isfinite(scale), scale, 1.0)


def compare(img, ref, pixel_angle, o=None, d=None, subs=None, segs=None):
    """Image error of `img` against the reference render `ref` (both `image` outputs).

    `geometry_px`: `geometry_error` (needs the rays and `segs`). Pixels where both hit the
    same surface (the same segment, or depths within one pixel footprint): depth error in
    pixel footprints and colour difference in 8-bit levels. `coverage_changed_pixels`: the
    others where either hits (another tube in front, or hit / miss)."""
    depth, piece, colour, _ = img
    rdepth, rpiece, rcolour, rnormal = ref
    seg = None if subs is None else np.asarray(subs.segment)
    both = np.isfinite(depth) & np.isfinite(rdepth)
    foot = np.where(both, rdepth, 1.0) * pixel_angle
    same_seg = both & (piece >= 0) & (rpiece >= 0)
    if seg is not None:
        same_seg &= seg[np.maximum(piece, 0)] == seg[np.maximum(rpiece, 0)]
    same = both & (same_seg | (np.abs(np.where(both, depth, 0.0) - np.where(both, rdepth, 0.0)) < foot))
    px = np.abs(depth[same] - rdepth[same]) / foot[same]
    dc = np.abs(colour[same] - rcolour[same]).max(axis=1) * 255
    moved = ~same & (np.isfinite(depth) | np.isfinite(rdepth))
    out = {
        "pixels_hit": int(np.isfinite(rdepth).sum()),
        "same_surface_pixels": int(same.sum()),
        "depth_px_max": float(px.max()) if px.size else 0.0,
        "depth_px_p99": float(np.percentile(px, 99)) if px.size else 0.0,
        "colour_levels_max": float(dc.max()) if dc.size else 0.0,
        "colour_levels_p99": float(np.percentile(dc, 99)) if dc.size else 0.0,
        "pixels_over_2_levels": int((dc > 2).sum()),
        "coverage_changed_pixels": int(moved.sum()),
    }
    if segs is not None:
        g = geometry_error(img, ref, o, d, segs, pixel_angle)
        out["geometry_px_max"] = float(g.max())
        out["geometry_px_p99"] = float(np.percentile(g[np.isfinite(depth) | np.isfinite(rdepth)], 99))
        out["pixels_over_half_px"] = int((g > 0.5).sum())
    return out


def view_camera(tubes, view, size):
    """The paper's far / close orbit views at `size` x `size`, or ("far-1080p",
    "close-1080p") the centre `size` x `size` tile of the 1920 x 1080 frame (the paper's
    viewport: its pixel angle, without rendering 2 million pixels)."""
    import dataclasses

    from tubejax.camera import orbit_camera

    base, _, hd = view.partition("-")
    if not hd:
        return orbit_camera(tubes, angle=30.0, view=base, width=size, height=size)
    full = orbit_camera(tubes, angle=30.0, view=base, width=1920, height=1080)
    fov = 2 * np.degrees(np.arctan(np.tan(np.radians(full.fov_y) / 2) * size / 1080))
    return dataclasses.replace(full, fov_y=fov, width=size, height=size)


def run_view(name, tubes, view, method_name, size, variants, fixed, check_trace, repeat=1):
    import jax.numpy as jnp

    from tubejax.camera import orbit_camera
    from tubejax.methods import get_method

    method = get_method(method_name)
    cam = view_camera(tubes, view, size)
    pixel_angle = 2 * np.tan(np.radians(cam.fov_y) / 2) / cam.height
    o, d = cam.rays(np.float32)
    subs = pieces(tubes, method.control_points)
    ri, si = candidates(o, d, subs, cam.near)
    color_on = tubes.color is not None
    row = {"dataset": name, "view": view, "method": method_name, "pixels": size * size, "fragments": int(ri.size), "pixel_angle": pixel_angle}
    renders, seconds = {}, {}
    for n in fixed:
        res, seconds[n], _ = evaluate(method, o, d, subs, cam.near, ri, si, n, repeat=repeat)
        renders[n] = image(o.shape[0], ri, si, res, d, color_on)
    ref = renders[30]
    segs = piece_segments(subs)
    row["fixed"] = {str(n): {"seconds": seconds[n], **compare(renders[n], ref, pixel_angle, o, d, subs, segs)} for n in fixed}
    if check_trace:
        import tubejax

        from tubejax.render import BACKGROUND, shade

        tr = tubejax.trace(o, d, tubes, iterations=10, near=cam.near, method=method_name)
        dep = np.where(tr.hit, tr.distance, np.inf)
        albedo = np.asarray(tr.color, np.float64) if color_on else np.full((o.shape[0], 3), 0.8)
        col = np.where(tr.hit[:, None], shade(albedo, np.asarray(tr.normal, np.float64), d.astype(np.float64)), BACKGROUND)
        # trace reports segments, not pieces: compare as same-surface by depth only.
        row["check_against_trace_10"] = compare((renders[10][0], np.full(o.shape[0], -1), renders[10][2], None), (dep, np.full(o.shape[0], -1), col, np.asarray(tr.normal, np.float64)), pixel_angle, d=d)
    row["adaptive"] = {}
    from tubejax.methods import min_iterations_for

    for spec in variants:
        frac = variant_name(spec)
        var = {**spec, "min_iterations": spec["min_iterations"] or min_iterations_for(method)}
        counts = adaptive_counts(o, subs, ri, si, pixel_angle, var)
        res, sec_plain, trips_plain = evaluate(method, o, d, subs, cam.near, ri, si, counts, repeat=repeat)
        img = image(o.shape[0], ri, si, res, d, color_on)
        res_g, sec_group, trips_group = evaluate_grouped(method, o, d, subs, cam.near, ri, si, counts, repeat=repeat)
        same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(res, res_g))
        err = compare(img, ref, pixel_angle, o, d, subs, segs)
        # The smallest fixed count at least as accurate in geometry and colour.
        keys = ("geometry_px_max", "colour_levels_max")
        ok = [n for n in fixed if all(row["fixed"][str(n)][k] <= err[k] for k in keys)]
        row["adaptive"][frac] = {
            **var,
            "default_minimum": spec["min_iterations"] is None,
            "mean_iterations": float(counts.mean()),
            "histogram": {str(int(k)): int(v) for k, v in zip(*np.unique(counts, return_counts=True))},
            "max_iterations": int(counts.max()),
            "fixed_as_accurate": min(ok) if ok else None,
            "loop_trips_per_fragment_vmap": trips_plain / ri.size,
            "loop_trips_per_fragment_grouped": trips_group / ri.size,
            "seconds_vmap": sec_plain,
            "seconds_grouped": sec_group,
            "grouped_equals_vmap": bool(same),
            **err,
        }
        a = row["adaptive"][frac]
        print(f"{name:8s} {view:5s} {method_name:9s} {frac:24s} mean {a['mean_iterations']:.2f} it (max {a['max_iterations']}; fixed as accurate {a['fixed_as_accurate']}), geometry {a['geometry_px_max']:.3f} px ({a['pixels_over_half_px']} over 0.5), depth {a['depth_px_max']:.2e} px, colour {a['colour_levels_max']:.1f} levels, "
              f"coverage changed {a['coverage_changed_pixels']} px, "
              f"time vmap {sec_plain:.2f}s grouped {sec_group:.2f}s fixed10 {row['fixed']['10']['seconds']:.2f}s", flush=True)
    return row


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from tubejax import datasets

    size = 96 if quick else 256
    sets = {"helices": datasets.default_scene(), "bundle": datasets.bundle(24 if quick else 60, 600 if quick else 3000, seed=seed)}
    variants = VARIANTS[:2] if quick else VARIANTS
    fixed = (4, 6, 8, 10, 12, 16, 30) if quick else FIXED
    methods = ("bisection",) if quick else ("bisection", "cubic")
    repeat = 1
    result = metadata({"size": size, "datasets": {k: int(v.num_segments) for k, v in sets.items()}, "variants": variants, "fixed": fixed, "methods": methods, "batch": BATCH, "dtype": "float32", "views": VIEWS, "timing": f"best of {repeat}"}, seed)
    rows = []
    for name, tubes in sets.items():
        for view in VIEWS:
            for m in methods:
                rows.append(run_view(name, tubes, view, m, size, variants, fixed, check_trace=(name == "helices" and view == "far"), repeat=repeat))
    result["rows"] = rows
    path = write_json("adaptive_iterations", result, out)
    plot(result, FIGS / "adaptive_iterations.png")
    print("wrote", path)
    return result


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    panels = (("geometry_px_max", "max geometric error (pixel footprints)", 1e-5), ("colour_levels_max", "max colour difference (8-bit levels), same surface", 1e-2))
    for ax, (key, ylabel, floor) in zip(axes[:2], panels):
        for k, row in enumerate(rows):
            ns = [int(n) for n in row["fixed"]]
            ax.plot(ns, [max(row["fixed"][str(n)][key], floor) for n in ns], "-", color=f"C{k}", lw=1, label=f"{row['dataset']} {row['view']} {row['method']}")
            for frac, a in row["adaptive"].items():
                if a["fraction"] != 0.5:
                    continue
                marker = "x" if not a["default_minimum"] else ("D" if a.get("normal_tolerance") else "*")
                ax.plot(a["mean_iterations"], max(a[key], floor), marker, color=f"C{k}", ms=7 if marker == "*" else 5)
        ax.set_yscale("log")
        ax.set_xlim(3.5, 16.5)
        ax.set_xlabel("iterations per fragment")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
    axes[0].axhline(0.5, color="k", lw=0.8, ls=":")
    axes[0].annotate("bound 0.5 px", (12, 0.55), fontsize=7)
    axes[1].legend(fontsize=6)
    axes[0].set_title("Geometry: hit points and silhouettes vs the bound")
    axes[1].set_title("Shading: normal error from the parameter error")
    ax = axes[2]
    labels, vals = [], []
    for row in rows:
        a = row["adaptive"].get("0.5px min default") or next(iter(row["adaptive"].values()))
        labels.append(f"{row['dataset'][:5]}\n{row['view']}\n{row['method'][:4]}")
        vals.append((10, a["fixed_as_accurate"] or 0, a["mean_iterations"], a["loop_trips_per_fragment_vmap"], a["loop_trips_per_fragment_grouped"]))
    vals = np.array(vals, float)
    x = np.arange(len(labels))
    names = ("fixed 10", "fixed, as accurate", "adaptive mean", "vmap: loop trips", "sorted batches: loop trips")
    for j, nm in enumerate(names):
        ax.bar(x + (j - 2) * 0.16, vals[:, j], 0.16, label=nm)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, fontsize=6)
    ax.set_ylabel("iterations per fragment")
    ax.set_title("Adaptive count (0.5 px, default fewest) against fixed counts")
    ax.legend(fontsize=6)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.text(0.01, 0.01, "Lines: fixed counts. Markers: adaptive, 0.5 px bound, at their mean count: x fewest halvings 4, * the method's fewest (6, cubic 7: the default), "
             "diamond that + normal tolerance 0.01 rad. Errors against the 30-iteration render of the same method; 0 drawn at the floor.", fontsize=7)
    save_figure(fig, path, dpi=120)


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    a = ap.parse_args()
    main(seed=a.seed, quick=a.quick, out=out_path(a, "adaptive_iterations"))
