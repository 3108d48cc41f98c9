"""Stability where methods fail: every method on a catalogue of hard cases, in float32.

Each case is one Hermite segment (rounded to float32, the rendering precision) and a fan
of rays. Each method is compared with the float64 reference of *its own* geometry: the
cubic tube for `cubic`, the two quadratic halves (split constant 0.25, nearest over the
halves, as `trace` does) for the others, so the table shows failures of the method, not the
split's approximation (that is `split_constant.py`). Outcomes per case: rays whose hit/miss
agrees ("ok"), missed, false hits, NaN, and the largest distance error / radius among the
agreeing hits. Writes JSON, a markdown table and a PNG table.

    python experiments/stability.py [--quick]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments._common import FIGS, OUT, metadata, parser, save_figure, write_json  # noqa: E402
from tubejax.methods.cases import catalogue  # noqa: E402

#: Iterations per method for the table (the defaults a renderer would use).
ITERATIONS = {"bisection": 10, "newton": 6, "itp": 8, "quartic": 10, "cubic": 10, "sphere_tracing": 64}


def split_halves(seg, c=0.25):
    """The two quadratic halves of each segment as exact Hermite cubics (for the reference)."""
    from tubejax.methods.cases import bezier_pieces
    from tubejax.reference import Segments

    ctrl, rad, _, _ = bezier_pieces(seg, 3, c)
    out = []
    for k in range(2):
        b, rb = ctrl[:, k], rad[:, k]
        out.append(Segments(b[:, 0], 2 * (b[:, 1] - b[:, 0]), b[:, 2], 2 * (b[:, 2] - b[:, 1]), rb[:, 0], 2 * (rb[:, 1] - rb[:, 0]), rb[:, 2], 2 * (rb[:, 2] - rb[:, 1])))
    return out


def reference_for(seg, o, d, near, control_points):
    """Reference of the method's own geometry: the cubic, or nearest over the two halves."""
    from tubejax import reference

    if control_points == 4:
        r = reference.intersect_pairs(o, d, seg, near=near)
        return r, seg.radius(r["t"][:, None])[:, 0]
    parts = [reference.intersect_pairs(o, d, h, near=near) for h in split_halves(seg)]
    k = np.argmin(np.stack([p["distance"] for p in parts]), axis=0)
    r = {key: np.choose(k, [p[key] for p in parts]) if parts[0][key].ndim == 1 else np.where(k[:, None] == 0, parts[0][key], parts[1][key]) for key in ("distance", "t", "hit")}
    r["normal"] = np.where(k[:, None] == 0, parts[0]["normal"], parts[1]["normal"])
    r["t"] = 0.5 * (k + r["t"])
    r["hit"] = np.isfinite(r["distance"])
    return r, seg.radius(r["t"][:, None])[:, 0]


def run_case(name, case, method, iterations, dtype=np.float32):
    """Outcome of one method on one case: dict of counts and the largest error / radius."""
    from tubejax.methods import get_method
    from tubejax.methods.cases import bezier_pieces, errors, nearest_over_pieces

    seg, o, d, near = case
    m = get_method(method)
    ref, r = reference_for(seg, o, d, near, m.control_points)
    ctrl, rad, t0, dt = bezier_pieces(seg, m.control_points)
    res = nearest_over_pieces(method, o, d, ctrl, rad, t0, dt, iterations, near=near, dtype=dtype)
    e = errors(ref, *res, r)
    e["ok"] = e["rays"] - e["missed"] - e["false_hits"]
    return e


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from tubejax.methods import METHODS

    cases = catalogue(24 if quick else 64, seed)
    result = metadata({"dtype": "float32", "iterations": ITERATIONS, "rays_per_case": 24 if quick else 64, "split_constant": 0.25}, seed)
    result["table"] = {}
    for name, case in cases.items():
        result["table"][name] = {}
        for method in METHODS:
            result["table"][name][method] = run_case(name, case, method, ITERATIONS[method])
        print(name, {m: (v["ok"], v["missed"], v["false_hits"], v["nan"], f"{v['distance_rel_max']:.1e}") for m, v in result["table"][name].items()}, flush=True)
    path = write_json("stability", result, out)
    md = markdown(result)
    (OUT / "stability.md").write_text(md)
    (FIGS / "stability.md").write_text(md)
    plot(result, FIGS / "stability.png")
    print("wrote", path)
    return result


def _cell(v):
    s = f"{v['ok']}/{v['rays']}"
    bad = [f"{v['missed']} miss" if v["missed"] else "", f"{v['false_hits']} false" if v["false_hits"] else "", f"{v['nan']} NaN" if v["nan"] else ""]
    bad = ", ".join(b for b in bad if b)
    return f"{s} {('(' + bad + ')') if bad else ''} err {v['distance_rel_max']:.0e}".replace("  ", " ")


def markdown(result) -> str:
    methods = list(next(iter(result["table"].values())))
    lines = [
        "Stability (float32; ok/rays, failures, max distance error / radius among agreeing hits)",
        "",
        "| case | " + " | ".join(f"{m} ({result['config']['iterations'][m]})" for m in methods) + " |",
        "| --- | " + " | ".join("---" for _ in methods) + " |",
    ]
    for name, row in result["table"].items():
        lines.append(f"| {name} | " + " | ".join(_cell(row[m]) for m in methods) + " |")
    return "\n".join(lines) + "\n"


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(next(iter(result["table"].values())))
    names = list(result["table"])
    frac = np.array([[1 - result["table"][c][m]["ok"] / result["table"][c][m]["rays"] for m in methods] for c in names])
    fig, ax = plt.subplots(figsize=(12, 0.5 * len(names) + 1.5))
    ax.imshow(0.45 * np.minimum(frac * 5, 1.0), cmap="Reds", vmin=0, vmax=1, aspect="auto")
    for i, c in enumerate(names):
        for j, m in enumerate(methods):
            v = result["table"][c][m]
            txt = f"{v['ok']}/{v['rays']}"
            if v["missed"] or v["false_hits"] or v["nan"]:
                txt += f"\nm{v['missed']} f{v['false_hits']} n{v['nan']}"
            txt += f"\n{v['distance_rel_max']:.0e}"
            ax.text(j, i, txt, ha="center", va="center", fontsize=6.5)
    ax.set_xticks(range(len(methods)), [f"{m} ({result['config']['iterations'][m]})" for m in methods], fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_title("Hard cases, float32: ok/rays, m=missed f=false n=NaN, max distance error / radius", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)


if __name__ == "__main__":
    ap = parser(__doc__)
    a = ap.parse_args()
    main(seed=a.seed, quick=a.quick, out=a.out)
