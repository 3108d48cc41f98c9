"""Stability where methods fail: every method on a catalogue of hard cases, in float32.

The catalogue and the harness are `tubejax.testing.stability_catalogue` and `run_case`.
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
from experiments._common import FIGS, OUT, metadata, out_path, parser, save_figure, write_json  # noqa: E402
from experiments._docs import block  # noqa: E402

#: Iterations per method for the table (the defaults a renderer would use).
ITERATIONS = {"bisection": 10, "newton": 6, "itp": 8, "quartic": 10, "cubic": 10, "sphere_tracing": 64}


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from tubejax.methods import METHODS
    from tubejax.testing import run_case, stability_catalogue

    cases = stability_catalogue(24 if quick else 64, seed)
    result = metadata({"dtype": "float32", "iterations": ITERATIONS, "rays_per_case": 24 if quick else 64, "split_constant": 0.25}, seed)
    result["table"] = {}
    for name, case in cases.items():
        result["table"][name] = {}
        for method in METHODS:
            result["table"][name][method] = run_case(case, method, ITERATIONS[method])
        print(name, {m: (v["ok"], v["missed"], v["false_hits"], v["nan"], f"{v['distance_rel_max']:.1e}") for m, v in result["table"][name].items()}, flush=True)
    path = write_json("stability", result, out)
    md = markdown(result)
    OUT.mkdir(parents=True, exist_ok=True)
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


@block("table")
def doc_table(result) -> str:
    """The table, after a line on the default method's failures over the whole catalogue."""
    from tubejax.methods import DEFAULT_METHOD

    rows = [row[DEFAULT_METHOD] for row in result["table"].values()]
    bad = {k: sum(r[k] for r in rows) for k in ("missed", "false_hits", "nan")}
    rays = sum(r["rays"] for r in rows)
    verdict = "no miss, no false hit and no NaN" if not any(bad.values()) else f"missed hits: {bad['missed']}, false hits: {bad['false_hits']}, NaN: {bad['nan']},"
    head = f"`{result['command']}`: the default method (`{DEFAULT_METHOD}`, {result['config']['iterations'][DEFAULT_METHOD]} halvings) has {verdict} on the {len(rows)} hard cases ({rays} rays)."
    return head + "\n\n" + markdown(result)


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
    ap = parser(__doc__, record=True)
    a = ap.parse_args()
    main(seed=a.seed, quick=a.quick, out=out_path(a, "stability"))
