"""The split constant c: how far the two-quadratic tube lies from the cubic Hermite tube.

For each realistic segment (`tubejax.testing.realistic_segments`, three bend levels)
points are sampled on both surfaces (characteristic circles of the canal surface: on the
sphere at t, where (x - p).p' = -r r') and their distance to the *other* tube is taken; the
per-segment Hausdorff-type error is the largest of those, relative to the local radius.
Constants: 1/3 (paper), 0.25 (CGV), 0.2667 (OnTubeVis), the optimum of the mean error
found with optimistix (Nelder-Mead; the objective uses a dense-sample distance in JAX), and
the per-segment optimum (golden section per segment) as the bound a per-segment choice
could reach. Final errors use `tubejax.reference.tube_distance` (float64, refined). Also the
ray-hit distance error of the split (bisection, 30 halvings, float64) against the reference
hit on the cubic tube, relative to the radius.

    python experiments/split_constant.py [--quick] [--segments N]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments._common import FIGS, metadata, out_path, parser, save_figure, write_json  # noqa: E402
from experiments._docs import block, table  # noqa: E402

CONSTANTS = {"paper 1/3": 1.0 / 3.0, "CGV 0.25": 0.25, "OnTubeVis 0.2667": 0.2667}
BENDS = {"gentle": 0.15, "moderate": 1.0 / 3.0, "strong": 0.6}


def _bez(ctrl, u):
    """Bezier (K control points, leading axis 1 of `ctrl (n,K,...)`) at `u (T,)` and its derivative."""
    import jax.numpy as jnp

    k = ctrl.shape[1] - 1
    from math import comb

    basis = jnp.stack([comb(k, i) * u**i * (1 - u) ** (k - i) for i in range(k + 1)], axis=-1)  # (T,K)
    dbasis = jnp.stack([comb(k - 1, i) * u**i * (1 - u) ** (k - 1 - i) for i in range(k)], axis=-1)
    val = jnp.einsum("tk,nk...->nt...", basis, ctrl)
    der = k * jnp.einsum("tk,nk...->nt...", dbasis, jnp.diff(ctrl, axis=1))
    return val, der


def _pieces(seg, c):
    """Control points of the two halves `(n,2,3,3)`, `(n,2,3)` for constant c (traced; a
    scalar or one per segment)."""
    import jax.numpy as jnp

    c = jnp.asarray(c)
    c = c[:, None] if c.ndim else c

    def halves(n_i, t_i, n_j, t_j, cc):
        a2, b2 = n_i + cc * t_i, n_j - cc * t_j
        m = 0.5 * (a2 + b2)
        return jnp.stack([jnp.stack([n_i, a2, m], axis=1), jnp.stack([m, b2, n_j], axis=1)], axis=1)

    f = lambda a: jnp.asarray(a)  # noqa: E731
    return halves(f(seg.p0), f(seg.m0), f(seg.p1), f(seg.m1), c), halves(f(seg.r0), f(seg.dr0), f(seg.r1), f(seg.dr1), c[..., 0] if c.ndim else c)


def _cubic(seg):
    import jax.numpy as jnp

    f = lambda a: jnp.asarray(a)  # noqa: E731
    p = jnp.stack([f(seg.p0), f(seg.p0) + f(seg.m0) / 3, f(seg.p1) - f(seg.m1) / 3, f(seg.p1)], axis=1)
    r = jnp.stack([f(seg.r0), f(seg.r0) + f(seg.dr0) / 3, f(seg.r1) - f(seg.dr1) / 3, f(seg.r1)], axis=1)
    return p, r


def circle_points(ctrl, rad, u, angles):
    """Points of the characteristic circles at `u`: `(n, T*A, 3)` and the local radius `(n, T*A)`."""
    import jax.numpy as jnp

    p, dp = _bez(ctrl, u)
    r, dr = _bez(rad, u)
    s2 = jnp.sum(dp * dp, axis=-1)
    centre = p - (r * dr / s2)[..., None] * dp
    rho = r * jnp.sqrt(jnp.clip(1 - dr * dr / s2, 0.0, 1.0))
    tangent = dp / jnp.sqrt(s2)[..., None]
    helper = jnp.where(jnp.abs(tangent[..., :1]) < 0.57, jnp.array([1.0, 0, 0]), jnp.array([0.0, 1, 0]))
    e1 = jnp.cross(tangent, helper)
    e1 = e1 / jnp.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = jnp.cross(tangent, e1)
    ca, sa = jnp.cos(angles), jnp.sin(angles)
    pts = centre[:, :, None] + rho[:, :, None, None] * (ca[:, None] * e1[:, :, None] + sa[:, None] * e2[:, :, None])
    n = ctrl.shape[0]
    return pts.reshape(n, -1, 3), jnp.broadcast_to(r[:, :, None], pts.shape[:3]).reshape(n, -1)


def surfaces(seg, c, t_samples=17, n_angles=16):
    """Sample points on the split tube and on the cubic tube, with their local radii."""
    import jax.numpy as jnp

    u = jnp.linspace(0.0, 1.0, t_samples)
    a = jnp.linspace(0, 2 * jnp.pi, n_angles, endpoint=False)
    qc, qr = _pieces(seg, c)
    pq = [circle_points(qc[:, k], qr[:, k], u, a) for k in range(2)]
    split_pts = jnp.concatenate([pq[0][0], pq[1][0]], axis=1)
    split_r = jnp.concatenate([pq[0][1], pq[1][1]], axis=1)
    cc, cr = _cubic(seg)
    cub_pts, cub_r = circle_points(cc, cr, jnp.linspace(0.0, 1.0, 2 * t_samples - 1), a)
    return split_pts, split_r, cub_pts, cub_r, (qc, qr), (cc, cr)


def dense_distance(pts, ctrl, rad, samples=257):
    """min over dense samples of |x - p(t)| - r(t), per point: `(n, P)` (JAX, for optimising)."""
    import jax.numpy as jnp

    p, _ = _bez(ctrl, jnp.linspace(0.0, 1.0, samples))
    r, _ = _bez(rad, jnp.linspace(0.0, 1.0, samples))
    d = jnp.linalg.norm(pts[:, :, None, :] - p[:, None], axis=-1) - r[:, None]
    return jnp.min(d, axis=-1)


def dense_error(seg, c):
    """Per-segment Hausdorff-type error relative to radius, with dense-sample distances (JAX)."""
    import jax.numpy as jnp

    sp, sr, cp, cr_, (qc, qr), (cc, crad) = surfaces(seg, c, 9, 8)
    d1 = jnp.abs(dense_distance(sp, cc, crad)) / sr
    d2 = jnp.abs(jnp.minimum(dense_distance(cp, qc[:, 0], qr[:, 0]), dense_distance(cp, qc[:, 1], qr[:, 1]))) / cr_
    return jnp.maximum(jnp.max(d1, axis=1), jnp.max(d2, axis=1))


def _tube_distance(points, seg, chunk=8192):
    """`reference.tube_distance` in chunks of points (bounded memory)."""
    from tubejax import reference

    n = points.shape[0]
    return np.concatenate([reference.tube_distance(points[s : s + chunk], seg.take(np.arange(s, min(s + chunk, n))), samples=257) for s in range(0, n, chunk)])


def reference_error(seg, c):
    """Per-segment error with the float64 reference distance (refined): `(n,)`; `c` a scalar
    or one per segment."""
    from tubejax import reference

    sp, sr, cp, cr_, (qc, qr), _ = surfaces(seg, c)
    sp, sr, cp, cr_, qc, qr = (np.asarray(a) for a in (sp, sr, cp, cr_, qc, qr))
    n, P = sp.shape[:2]
    rep = lambda s: s.take(np.repeat(np.arange(n), P))  # noqa: E731
    d1 = np.abs(_tube_distance(sp.reshape(-1, 3), rep(seg))).reshape(n, P) / sr
    halves = []
    for k in range(2):
        b, rb = qc[:, k], qr[:, k]
        halves.append(reference.Segments(b[:, 0], 2 * (b[:, 1] - b[:, 0]), b[:, 2], 2 * (b[:, 2] - b[:, 1]), rb[:, 0], 2 * (rb[:, 1] - rb[:, 0]), rb[:, 2], 2 * (rb[:, 2] - rb[:, 1])))
    Q = cp.shape[1]
    d2 = np.minimum(*(_tube_distance(cp.reshape(-1, 3), h.take(np.repeat(np.arange(n), Q))) for h in halves))
    d2 = np.abs(d2).reshape(n, Q) / cr_
    return np.maximum(d1.max(axis=1), d2.max(axis=1))


def optimum(seg):
    """c minimising the mean per-segment error (optimistix Nelder-Mead on the dense objective)."""
    import jax.numpy as jnp
    import optimistix as optx

    fn = lambda c, _: jnp.mean(dense_error(seg, c[0]))  # noqa: E731
    sol = optx.minimise(fn, optx.NelderMead(rtol=1e-5, atol=1e-6), jnp.array([0.25]), max_steps=200, throw=False)
    return float(sol.value[0])


def per_segment_optimum(seg, lo=0.15, hi=0.4, iters=30):
    """Each segment's own best c (golden section on the dense objective)."""
    g = (np.sqrt(5) - 1) / 2
    a, b = np.full(len(seg), lo), np.full(len(seg), hi)
    for _ in range(iters):
        c1, c2 = b - g * (b - a), a + g * (b - a)
        left = _vector_error(seg, c1) < _vector_error(seg, c2)
        a, b = np.where(left, a, c1), np.where(left, c2, b)
    return 0.5 * (a + b)


def _vector_error(seg, cs):
    """dense_error with a different c per segment."""
    import jax
    import jax.numpy as jnp

    fn = jax.vmap(lambda c, *arrs: dense_error(_Seg(*[a[None] for a in arrs]), c)[0])
    return np.asarray(fn(jnp.asarray(cs), *(jnp.asarray(getattr(seg, k)) for k in _FIELDS)))


_FIELDS = ("p0", "m0", "p1", "m1", "r0", "dr0", "r1", "dr1")


class _Seg:
    def __init__(self, *arrs):
        for k, a in zip(_FIELDS, arrs):
            setattr(self, k, a)


def ray_error(seg, c, seed):
    """Ray-hit error of the split (bisection, 30 halvings, float64) against the cubic tube."""
    from tubejax import reference
    from tubejax.testing import bezier_pieces, errors, nearest_over_pieces, rays_at

    o, d = rays_at(seg, seed=seed)
    ref = reference.intersect_pairs(o, d, seg)
    ctrl, rad, t0, dt = bezier_pieces(seg, 3, c)
    return errors(ref, *nearest_over_pieces("bisection", o, d, ctrl, rad, t0, dt, 30), seg.radius(ref["t"][:, None])[:, 0])


def stats(e):
    return {"median": float(np.median(e)), "p90": float(np.percentile(e, 90)), "max": float(np.max(e)), "mean": float(np.mean(e))}


def main(*, seed: int = 0, quick: bool = False, out=None, segments=None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from tubejax.testing import realistic_segments

    n = segments or (60 if quick else 400)
    result = metadata({"segments_per_bend": n, "bends_sigma": BENDS, "constants": CONSTANTS, "radius": [0.05, 0.3], "radius_slope": 0.3}, seed)
    result["bends"] = {}
    for b, (name, sigma) in enumerate(BENDS.items()):
        seg = realistic_segments(n, seed=seed + b, sigma=sigma)
        c_opt = optimum(seg)
        c_seg = per_segment_optimum(seg)
        row = {"optimum_c": c_opt, "per_segment_c": stats(c_seg), "surface_error": {}, "ray_error": {}}
        for label, c in {**CONSTANTS, "optimum (optimistix)": c_opt}.items():
            row["surface_error"][label] = stats(reference_error(seg, c))
            row["ray_error"][label] = ray_error(seg, c, seed + 100 + b)
        row["surface_error"]["per-segment optimum"] = stats(reference_error(seg, c_seg))
        result["bends"][name] = row
        print(name, f"c*={c_opt:.4f}", {k: f"{v['median']:.4f}/{v['p90']:.4f}/{v['max']:.4f}" for k, v in row["surface_error"].items()}, flush=True)
    path = write_json("split_constant", result, out)
    plot(result, FIGS / "split_constant.png")
    print("wrote", path)
    return result


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bends = list(result["bends"])
    labels = list(result["bends"][bends[0]]["surface_error"])
    fig, ax = plt.subplots(figsize=(8, 4))
    w = 0.8 / len(labels)
    for k, lab in enumerate(labels):
        med = [result["bends"][b]["surface_error"][lab]["median"] for b in bends]
        p90 = [result["bends"][b]["surface_error"][lab]["p90"] for b in bends]
        name = lab
        x = np.arange(len(bends)) + k * w
        ax.bar(x, med, w, label=name)
        ax.scatter(x, p90, color="k", marker="_", s=80, zorder=3)
    ax.set_xticks(np.arange(len(bends)) + 0.4 - w / 2, [f"{b} (c*={result['bends'][b]['optimum_c']:.3f})" for b in bends])
    ax.set_yscale("log")
    ax.set_ylabel("surface error / radius (bar: median, dash: p90)")
    ax.set_title("Two-quadratic split vs cubic Hermite tube (Hausdorff-type, per segment)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


@block("results")
def doc_results(d: dict) -> str:
    """Median (p90) surface error per constant and bend level, and the optimum c per level."""
    bends = d["bends"]
    labels = list(next(iter(bends.values()))["surface_error"])
    pct = lambda s: f"{100 * s['median']:.1f}% ({100 * s['p90']:.1f}%)"  # noqa: E731
    rows = [[label, *(pct(bends[b]["surface_error"][label]) for b in bends)] for label in labels]
    optimum = ", ".join(f"{b} {bends[b]['optimum_c']:.3f}" for b in bends)
    per_seg = ", ".join(f"{b} {bends[b]['per_segment_c']['median']:.3f}" for b in bends)
    return (
        f"`{d['command']}` ({d['config']['segments_per_bend']} segments per bend level, `tubejax.testing.realistic_segments`): "
        "Hausdorff-type surface error of the two-quadratic split against the cubic tube, over the radius, median (p90):\n\n"
        + table(["c", *(f"{b} bend" for b in bends)], rows)
        + f"\n\nThe optimistix optimum c: {optimum}; the per-segment optimum's median: {per_seg}."
    )


if __name__ == "__main__":
    ap = parser(__doc__, record=True)
    ap.add_argument("--segments", type=int, default=None, help="segments per bend level (default 400, 60 with --quick)")
    a = ap.parse_args()
    main(seed=a.seed, quick=a.quick, out=out_path(a, "split_constant"), segments=a.segments)
