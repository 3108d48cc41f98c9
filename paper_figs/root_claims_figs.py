"""Figures of the root-count study, drawn from experiments/out/root_claims*.json only.

    python paper_figs/root_claims_figs.py [path/to/root_claims.json]

- root_claims_fig4.png: in the style of the paper's Fig. 4, f = h - sqrt(g), its first
  three derivatives and g over t for a typical one-interval case, a two-interval case and
  the most extreme case found (a counterexample to the claims where the kernel misses the
  hit, if there is one), each taken from the JSON's cases, zoomed to its g > 0 intervals;
- root_claims_hist.png: histograms of the certified root counts of f', f'', f''' per
  interval (front branch, and back branch f', f''), split by interval kind, with the
  paper's bounds, and the violation rate of the f''' claim per distribution.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
KIND_LABEL = {"open": "both ends open (roots of g)", "half_open": "one end at t=0 or 1", "closed": "g > 0 on all of [0, 1]"}
KIND_COLOR = {"open": "#4477aa", "half_open": "#66ccee", "closed": "#ee6677"}
DERIVS = (("f1", "#228833", "f'"), ("f2", "#ccbb44", "f''"), ("f3", "#aa3377", "f'''"))


def _curves(case, lo=0.0, hi=1.0, n=4001):
    """g and f, f', f'', f''' on a t grid over [lo, hi] for a case dict (float64)."""
    sys.path.insert(0, str(ROOT))
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from tubejax.kernel import f_derivative, g_coefficients, poly_eval, ray_space

    args = [jnp.asarray(case[k], jnp.float64) for k in ("origin", "direction", "control", "control_radius")]
    q, r, _, offset, scale = ray_space(*args)
    h, g = g_coefficients(q, r)
    t = jnp.linspace(lo, hi, n)
    gv = np.asarray(poly_eval(g, t))
    inside = gv > 0
    out = {"t": np.asarray(t), "g": gv}
    for k in range(4):
        out[f"f{k}"] = np.where(inside, np.asarray(f_derivative(h, g, t, k)), np.nan)
    out["f0"] = float(offset) + float(scale) * out["f0"]  # world distance along the ray
    return out


def _panel(axes, case, title):
    t0 = min(iv["t0"] for iv in case["exact"])
    t1 = max(iv["t1"] for iv in case["exact"])
    pad = 0.08 * max(t1 - t0, 1e-9)
    c = _curves(case["case"], max(0.0, t0 - pad), min(1.0, t1 + pad))
    t = c["t"]
    ax_f, ax_d, ax_g = axes
    ax_f.plot(t, c["f0"], color="k", lw=1.5)
    ax_f.set_title(title, fontsize=9)
    for name, color, lab in DERIVS:
        v = c[name]
        ax_d.plot(t, np.arcsinh(v / (np.nanmedian(np.abs(v)) + 1e-300)), color=color, lw=1.2, label=lab)
    ax_d.axhline(0, color="0.6", lw=0.8)
    ax_g.plot(t, c["g"], color="#4477aa", lw=1.2)
    ax_g.axhline(0, color="0.6", lw=0.8)
    for iv in case["exact"]:
        for ax in axes:
            ax.axvspan(iv["t0"], iv["t1"], color="0.85", alpha=0.5, lw=0)
    counts = "\n".join(f"[{iv['t0']:.3f}, {iv['t1']:.3f}]: roots f' {iv['front1']}, f'' {iv['front2']}, f''' {iv['front3']}" for iv in case["exact"])
    ax_g.set_xlabel("t\n" + counts, fontsize=7)
    return ax_d


def _violates(ex):
    return any(iv["front1"] > 3 or iv["front2"] > 2 or iv["front3"] > 1 or iv["back1"] > 3 or iv["back2"] > 2 for iv in ex["exact"])


def _extreme(study):
    """The most telling counterexample: a claim-breaking case where the kernel misses."""
    for why in ("kernel_wrong_hit_iterations_40", "kernel_wrong_hit_iterations_10", "front2>2", "back2>2", "front_middle_min", "front3>1"):
        for ex in study["counterexamples"]:
            if ex["why"] == why and _violates(ex):
                return ex, why
    return study["worst"].get("front3"), "max roots of the third derivative"


def fig4(doc, out: Path) -> Path:
    study = doc["study"]
    picks = [(study["samples"].get("1_intervals"), "typical: one interval"), (study["samples"].get("2_intervals"), "two intervals")]
    ex, why = _extreme(study)
    if ex is not None:
        picks.append((ex, f"extreme: {why.replace('_iterations_', ' it=')} ({ex['distribution']})"))
    picks = [(p, t) for p, t in picks if p is not None]
    fig, axes = plt.subplots(3, len(picks), figsize=(4.6 * len(picks), 7.4), sharex="col", squeeze=False)
    for j, (case, title) in enumerate(picks):
        ax_d = _panel(axes[:, j], case, title)
        if j == 0:
            axes[0, j].set_ylabel("f(t): entry distance")
            axes[1, j].set_ylabel("asinh(f^(k) / median|f^(k)|)")
            axes[2, j].set_ylabel("g(t)")
            ax_d.legend(fontsize=7, loc="best")
    fig.suptitle("f = h - sqrt(g) and its derivatives (grey: certified g > 0 intervals)", fontsize=10)
    fig.tight_layout()
    path = out / "root_claims_fig4.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def hist(doc, out: Path) -> Path:
    study = doc["study"]
    total = study["total"]
    names = [("front1", "f' (front)", 3), ("front2", "f'' (front)", 2), ("front3", "f''' (both)", 1), ("back1", "f' (back)", 3), ("back2", "f'' (back)", 2)]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.4))
    width = 0.27
    for ax, (name, label, bound) in zip(axes.flat, names):
        for i, kind in enumerate(KIND_LABEL):
            h = np.asarray(total["hist"][kind][name], float)
            x = np.arange(len(h)) + (i - 1) * width
            ax.bar(x, np.where(h > 0, h, np.nan), width=width, color=KIND_COLOR[kind], label=KIND_LABEL[kind])
        ax.axvline(bound + 0.5, color="k", ls="--", lw=1)
        ax.text(bound + 0.55, 0.97, "paper's bound", transform=ax.get_xaxis_transform(), fontsize=7, va="top")
        ax.set_yscale("log")
        ax.set_xlim(-0.6, 6.6)
        ax.set_xlabel(f"roots of {label} per interval")
        ax.set_ylabel("intervals")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    ax = axes.flat[5]
    dists = list(study["per_distribution"])
    for i, kind in enumerate(KIND_LABEL):
        rates = []
        for d in dists:
            t = study["per_distribution"][d]["tally"]
            n = sum(t["hist"][kind]["front3"])
            rates.append(t["violations"][kind]["front3"] / n if n else np.nan)
        ax.bar(np.arange(len(dists)) + (i - 1) * width, np.array(rates) * 100, width=width, color=KIND_COLOR[kind])
    ax.set_xticks(np.arange(len(dists)), dists, rotation=60, fontsize=7)
    ax.set_ylabel("% of intervals of that kind")
    ax.set_title("more than one root of the third derivative, per distribution", fontsize=9)
    fig.suptitle(f"root counts per g > 0 interval, {study['cases']:.3g} cases (checker brackets that agree, exact recounts elsewhere)", fontsize=10)
    fig.tight_layout()
    path = out / "root_claims_hist.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def draw(json_path, out=None) -> list:
    json_path = Path(json_path)
    out = Path(out) if out else Path(__file__).resolve().parent
    doc = json.loads(json_path.read_text())
    return [fig4(doc, out), hist(doc, out)]


if __name__ == "__main__":
    path = sys.argv[1] if len(sys.argv) > 1 else ROOT / "experiments" / "out" / "root_claims.json"
    for p in draw(path):
        print("wrote", p)
