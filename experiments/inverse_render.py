"""Inverse rendering: tube node positions and radii recovered from GLSL depth and silhouette
images through the differentiable JAX renderer (`tubejax.render_diff`).

1. Tubes from nodes: two bent tubes (5 + 4 nodes), tangents and radius tangents Catmull-Rom
   from the nodes (so they move with them), radii 0.2 to 0.3, node spacing ~1.
2. Targets: `tubejax.gl.render_gl` (the GLSL pipeline, float32, the default `cubic` method)
   from several orbit views: depth (ray distance) and the hit mask.
3. Start: every node moved by 20% of the node spacing in a random direction, every radius
   scaled by 0.8 or 1.2.
4. Fit (optimistix Levenberg-Marquardt, float64; unknowns the node positions and the logs of
   the radii, so radii stay positive) of the residuals per view: depth difference
   on pixels where both images see the same segment (in units of the mean radius) and
   coverage - mask, the coverage
   being `render_diff`'s box filter of the silhouette, coarse to fine: a 4-pixel box, then the
   pixel, then depth alone (the hard target mask and the soft coverage differ at the edge
   pixels even at the truth; depth residuals vanish there).
5. Error before and after each phase: largest node displacement and largest radius error,
   over the mean radius (acceptance: < 1%), and the time.

Second example, real-shaped data: a tractography-like set (`tubejax.flows.tractography`)
fitted with `tubejax.fit`; the target image is rendered with radii that vary along and
between the tubes, and the radii are refined from a constant start to match it (positions
held).

Writes experiments/out/inverse_render.json (+ .npz of the images shown) and
paper_figs/inverse_render.png.

    python experiments/inverse_render.py [--quick]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments._common import DATA, FIGS, OUT, metadata, out_path, parser, save_figure, write_json  # noqa: E402
from experiments._docs import block, count, load_range, num, table  # noqa: E402

#: The scene: nodes of two tubes (indices into P) and their radii.
CHAINS = (np.arange(0, 5), np.arange(5, 9))
POSITIONS = np.array(
    [[-2.0, -0.5, 0.0], [-1.0, 0.3, 0.4], [0.0, 0.6, 0.0], [1.0, 0.2, -0.5], [1.8, -0.6, -0.2],
     [-1.2, -1.5, -0.8], [-0.3, -0.9, 0.6], [0.6, -1.4, 0.9], [1.5, -0.8, 0.3]]
)  # fmt: skip
RADII = np.array([0.25, 0.3, 0.22, 0.28, 0.2, 0.22, 0.26, 0.3, 0.24])
#: (orbit angle, elevation) of the views, degrees.
VIEWS = ((0, 20), (90, 30), (45, 70), (200, -15))
PERTURBATION = 0.2


def catmull_rom(p):
    """Catmull-Rom tangents along the first axis of `p` (jax.numpy; one-sided at the ends)."""
    import jax.numpy as jnp

    return jnp.concatenate([p[1:2] - p[:1], 0.5 * (p[2:] - p[:-2]), p[-1:] - p[-2:-1]])


def tubes_from_nodes(position, radius, chains, dtype=None):
    """`Tubes` whose tangents follow the nodes (differentiable in position and radius)."""
    import jax.numpy as jnp

    import tubejax

    dtype = dtype or position.dtype
    seg = np.concatenate([np.stack([c[:-1], c[1:]], 1) for c in chains])
    tan = jnp.concatenate([catmull_rom(position[c]) for c in chains])
    rtan = jnp.concatenate([catmull_rom(radius[c][:, None])[:, 0] for c in chains])
    cast = lambda a: jnp.asarray(a).astype(dtype)  # noqa: E731
    return tubejax.Tubes(position=cast(position), radius=cast(radius), tangent=cast(tan), radius_tangent=cast(rtan), segments=jnp.asarray(seg, jnp.int32))


def targets(tubes32, cameras):
    """GLSL depth (0 on misses), hit mask and segment id per view."""
    from tubejax.gl import render_gl

    out = []
    for cam in cameras:
        img = render_gl(tubes32, cam)
        hit = img.segment >= 0
        out.append((np.where(hit, img.depth, 0.0), hit.astype(np.float64), img.segment))
    return out


def residuals(tubes, cameras, target, scale, width, silhouette=True):
    """Depth difference (over `scale`) on pixels where both images see the same segment (a
    pixel showing another tube is no depth residual), and coverage - mask, all views."""
    import jax.numpy as jnp

    import tubejax

    out = []
    for cam, (depth, mask, segment) in zip(cameras, target):
        img = tubejax.render_diff(tubes, cam, coverage_width=width if silhouette else None)
        both = img.hit & (img.segment == segment)
        out.append(jnp.where(both, img.depth - depth, 0.0).ravel() / scale)
        if silhouette:
            out.append((img.coverage - mask).ravel())
    return jnp.concatenate(out)


def fit_phases(y0, make_tubes, cameras, target, scale, phases, error):
    """Levenberg-Marquardt per phase `(name, width, silhouette, max_steps)`, from y0; returns
    the final y and one row per phase (steps, seconds, residual norm, errors)."""
    import optimistix as optx

    rows = [{"phase": "start", **error(y0)}]
    y = y0
    for name, width, silhouette, steps in phases:
        fn = lambda y, _, w=width, s=silhouette: residuals(make_tubes(y), cameras, target, scale, w, s)  # noqa: E731
        t0 = time.perf_counter()
        sol = optx.least_squares(fn, optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12), y, max_steps=steps, throw=False)
        y = sol.value
        res = np.asarray(fn(y, None))
        rows.append({"phase": name, "steps": int(sol.stats["num_steps"]), "seconds": time.perf_counter() - t0, "residual_rms": float(np.sqrt(np.mean(res**2))), **error(y)})
        print(rows[-1], flush=True)
    return y, rows


def depth_images(tubes, cameras):
    import tubejax

    return [np.where(np.asarray(im.hit), np.asarray(im.depth), np.nan) for im in (tubejax.render_diff(tubes, c, coverage_width=None) for c in cameras)]


def nodes_example(quick):
    """The main example: positions and radii of the two-tube scene."""
    import jax.numpy as jnp

    import tubejax

    size = 48 if quick else 64
    true = tubes_from_nodes(jnp.asarray(POSITIONS), jnp.asarray(RADII), CHAINS)
    views = VIEWS[:3] if quick else VIEWS
    cameras = [tubejax.orbit_camera(true, angle=a, elevation=e, width=size, height=size) for a, e in views]
    target = targets(tubes_from_nodes(jnp.asarray(POSITIONS), jnp.asarray(RADII), CHAINS, jnp.float32), cameras)
    rng = np.random.default_rng(0)
    u = rng.normal(size=POSITIONS.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    spacing = float(np.mean([np.linalg.norm(np.diff(POSITIONS[c], axis=0), axis=1).mean() for c in CHAINS]))
    y0 = (jnp.asarray(POSITIONS + PERTURBATION * spacing * u), jnp.log(jnp.asarray(RADII * (1 + PERTURBATION * rng.choice([-1.0, 1.0], RADII.shape)))))
    scale = float(RADII.mean())

    def error(y):
        pos, rad = np.asarray(y[0]), np.exp(np.asarray(y[1]))
        dp, dr = np.linalg.norm(pos - POSITIONS, axis=1) / scale, np.abs(rad - RADII) / scale
        return {"position_error_max": float(dp.max()), "position_error_median": float(np.median(dp)), "radius_error_max": float(dr.max()), "radius_error_median": float(np.median(dr))}

    steps = 12 if quick else 40
    phases = [("silhouette 4 px + depth", 4.0, True, steps), ("silhouette 1 px + depth", 1.0, True, steps), ("depth", 1.0, False, steps)]
    make = lambda y: tubes_from_nodes(y[0], jnp.exp(y[1]), CHAINS)  # noqa: E731
    t0 = time.perf_counter()
    y, rows = fit_phases(y0, make, cameras, target, scale, phases, error)
    total = time.perf_counter() - t0
    images = {"target": [np.where(m > 0, d, np.nan) for d, m, _ in target], "start": depth_images(make(y0), cameras), "recovered": depth_images(make(y), cameras)}
    config = {"image": size, "views": [list(v) for v in views], "nodes": len(RADII), "perturbation": f"{PERTURBATION:.0%} of the node spacing ({spacing:.3f}) per node, radii x (1 +- {PERTURBATION})", "mean_radius": scale}
    return {"config": config, "phases": rows, "seconds": total, "accepted": rows[-1]["position_error_max"] < 0.01 and rows[-1]["radius_error_max"] < 0.01}, images


def tractography_example(quick):
    """Radii of fitted tractography tubes refined to match a target image (positions held)."""
    import jax.numpy as jnp

    import tubejax
    from tubejax import fit as F
    from tubejax.flows import tractography

    n = 12 if quick else 30
    pl = tractography(n, 50 * n, seed=0)
    t0 = time.perf_counter()
    fitted = F.fit(pl, 0.25, dtype=np.float64).tubes
    fit_seconds = time.perf_counter() - t0
    rng = np.random.default_rng(1)
    nodes = fitted.num_nodes
    base = 1.0  # mm
    true_r = base * rng.uniform(0.8, 1.2, nodes)  # target: +-20% per node
    size = 64 if quick else 128  # the whole set in view: tubes 1 (quick) to 2 pixels wide
    truth = eqx_radius(fitted, true_r)
    cameras = [tubejax.orbit_camera(truth, angle=a, elevation=e, width=size, height=size) for a, e in ((30, 20), (120, 10), (250, 60))]
    target = targets(eqx_radius(fitted, true_r, np.float32), cameras)
    make = lambda y: eqx_radius(fitted, jnp.exp(y))  # noqa: E731

    def error(y):
        e = np.abs(np.exp(np.asarray(y)) - true_r) / base
        return {"radius_error_max": float(e.max()), "radius_error_median": float(np.median(e))}

    steps = 8 if quick else 25
    phases = [("silhouette 2 px + depth", 2.0, True, steps), ("depth", 1.0, False, steps)]
    y0 = jnp.full(nodes, np.log(base))
    t1 = time.perf_counter()
    y, rows = fit_phases(y0, make, cameras, target, base, phases, error)
    total = time.perf_counter() - t1
    images = {"target": [np.where(m > 0, d, np.nan) for d, m, _ in target[:1]], "start": depth_images(make(y0), cameras[:1]), "recovered": depth_images(make(y), cameras[:1])}
    config = {"streamlines": n, "points": pl.num_points, "fit_tolerance_mm": 0.25, "nodes": nodes, "segments": fitted.num_segments, "image": size, "start_radius": base}
    return {"config": config, "fit_seconds": fit_seconds, "phases": rows, "seconds": total, "true_radius": true_r.tolist(), "recovered_radius": np.exp(np.asarray(y)).tolist()}, images


def eqx_radius(tubes, radius, dtype=None):
    """`tubes` with node radii `radius` (radius tangents Catmull-Rom along each chain)."""
    import equinox as eqx
    import jax.numpy as jnp

    seg = np.asarray(tubes.segments)
    chains = _chains(seg)
    radius = jnp.asarray(radius)
    rtan = jnp.concatenate([catmull_rom(radius[c][:, None])[:, 0] for c in chains])
    out = eqx.tree_at(lambda tb: (tb.radius, tb.radius_tangent), tubes, (radius.astype(tubes.position.dtype), rtan.astype(tubes.position.dtype)))
    if dtype is not None:
        out = eqx.tree_at(lambda tb: (tb.position, tb.radius, tb.tangent, tb.radius_tangent), out, tuple(jnp.asarray(getattr(out, k)).astype(dtype) for k in ("position", "radius", "tangent", "radius_tangent")))
    return out


def _chains(seg):
    """Node index arrays of the chains of consecutive segments (i, i+1)."""
    starts = [0] + [k for k in range(1, len(seg)) if seg[k, 0] != seg[k - 1, 1]]
    ends = starts[1:] + [len(seg)]
    return [np.arange(seg[a, 0], seg[b - 1, 1] + 1) for a, b in zip(starts, ends)]


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    result = metadata({"quick": quick}, seed)
    nodes, img_nodes = nodes_example(quick)
    tract, img_tract = tractography_example(quick)
    result.update(nodes=nodes, tractography=tract)
    path = write_json("inverse_render", result, out)
    images = (OUT if path.parent == DATA else path.parent) / f"{path.stem}.npz"  # the figure's images: not a result of record
    np.savez_compressed(images, **{f"nodes_{k}_{i}": a for k, v in img_nodes.items() for i, a in enumerate(v)}, **{f"tract_{k}_{i}": a for k, v in img_tract.items() for i, a in enumerate(v)})
    plot(result, images, FIGS / "inverse_render.png")
    print("wrote", path)
    return result


def plot(result, images, path):
    """Figure from the JSON and the images it wrote: depth per view (target, start,
    recovered), the error per phase, and the tractography refinement."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img = np.load(images)
    nviews = len(result["nodes"]["config"]["views"])
    fig = plt.figure(figsize=(3.0 * (nviews + 1), 12))
    grid = fig.add_gridspec(4, nviews + 1)
    for i in range(nviews):
        target = img[f"nodes_target_{i}"]
        lo, hi = np.nanmin(target), np.nanmax(target)
        for row, key in enumerate(("target", "start", "recovered")):
            ax = fig.add_subplot(grid[row, i])
            ax.imshow(img[f"nodes_{key}_{i}"], cmap="viridis", vmin=lo, vmax=hi)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_ylabel({"target": "target (GLSL)", "start": "start (20% off)", "recovered": "recovered"}[key])
            if row == 0:
                ax.set_title(f"view {result['nodes']['config']['views'][i]}", fontsize=9)
    ax = fig.add_subplot(grid[0:2, nviews])
    phases = result["nodes"]["phases"]
    x = np.arange(len(phases))
    for key, label in (("position_error_max", "position, max"), ("radius_error_max", "radius, max"), ("position_error_median", "position, median")):
        ax.semilogy(x, [max(p[key], 1e-7) for p in phases], "o-", label=label)
    ax.axhline(0.01, color="k", ls=":", lw=1, label="1% of r")
    ax.set_xticks(x, [p["phase"].replace(" + ", "\n+ ") for p in phases], fontsize=7, rotation=30)
    ax.set_ylabel("error / mean radius")
    ax.legend(fontsize=7)
    ax.set_title(f"two tubes, {result['nodes']['config']['nodes']} nodes: {result['nodes']['seconds']:.0f} s", fontsize=9)
    tr = result["tractography"]
    for j, key in enumerate(("target", "start", "recovered")):
        ax = fig.add_subplot(grid[3, j])
        a = img[f"tract_{key}_0"]
        t = img["tract_target_0"]
        ax.imshow(a, cmap="magma", vmin=np.nanmin(t), vmax=np.nanmax(t))
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"tractography: {key}", fontsize=9)
    ax = fig.add_subplot(grid[3, 3 if nviews >= 3 else nviews])
    ax.plot(tr["true_radius"], tr["recovered_radius"], ".", ms=3)
    lim = [min(tr["true_radius"]), max(tr["true_radius"])]
    ax.plot(lim, lim, "k:", lw=1)
    ax.set_xlabel("true radius")
    ax.set_ylabel("recovered")
    last = tr["phases"][-1]
    ax.set_title(f"{tr['config']['nodes']} radii: max err {last['radius_error_max']:.1e}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


@block("nodes")
def doc_nodes(d: dict) -> str:
    """The two-tube example: errors after each phase."""
    n = d["nodes"]
    c = n["config"]
    rows = []
    for p in n["phases"]:
        label = f"start ({c['perturbation']})" if p["phase"] == "start" else p["phase"]
        rows.append([label, f"{num(p['position_error_max'])} / {num(p['position_error_median'])}", num(p["radius_error_max"]), f"{p['seconds']:.0f}" if "seconds" in p else ""])
    views = len(c["views"])
    steps = max(p.get("steps", 0) for p in n["phases"])
    verdict = "reached" if n["accepted"] else "NOT reached"
    return (
        f"`{d['command']}`: {views} views of {c['image']} x {c['image']}, at most {steps} steps per phase; "
        f"2 shared cores, load average {load_range(d)}:\n\n"
        + table([f"two tubes, {c['nodes']} nodes (mean radius {c['mean_radius']:.3f})", "position error max / median", "radius error max", "seconds"], rows)
        + f"\n\n(errors over the mean radius; acceptance, below 0.01 for both largest errors: {verdict}.)"
    )


@block("tractography")
def doc_tractography(d: dict) -> str:
    """The fitted tractography tubes: radius errors after each phase."""
    t = d["tractography"]
    c = t["config"]
    steps = " -> ".join(f"{num(p['radius_error_max'])}" + (f" ({p['phase']}, {p['seconds']:.0f} s)" if "seconds" in p else "") for p in t["phases"])
    return (
        f"Fitted tractography tubes (`tubejax.flows.tractography`, {c['streamlines']} streamlines, {count(c['points'])} points, fitted at\n"
        f"{c['fit_tolerance_mm']} mm: {c['segments']} segments, {c['nodes']} nodes; 3 views of {c['image']} x {c['image']}, positions held): radii from a constant\n"
        f"{c['start_radius']:g} mm to targets of {c['start_radius']:g} mm x U(0.8, 1.2) per node: largest error {steps} mm."
    )


if __name__ == "__main__":
    args = parser(__doc__, record=True).parse_args()
    main(seed=args.seed, quick=args.quick, out=out_path(args, "inverse_render"))
