"""Segments needed against max error: the fitter against Catmull-Rom / RDP / splprep / DIPY baselines.

For each data set and tolerance, every method returns its fewest-segment result that keeps
every input point within the tolerance (distance to the centre curve and radius error,
measured by `tubejax.fit.measure` definitions on the returned tubes). Prints, for the
tractography-sized input (300 streamlines, 15,000 points), the time, node and segment
counts and errors of every method in the same run (`tubejax.bench.bench_fit_set`).

    python experiments/fit_reduction.py [--quick] [--seed 0] [--out experiments/out/fit_reduction.json]

Writes the JSON (config, seed, git revision, versions, metrics) and draws
`paper_figs/fit_reduction.png` from that JSON only (`plot`).
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

DEFAULT_OUT = HERE / "out" / "fit_reduction.json"
FIGURE = ROOT / "paper_figs" / "fit_reduction.png"


def datasets(seed: int, quick: bool) -> dict:
    """Name -> (polylines, tolerances, unit)."""
    from tubejax import flows
    from tubejax import Polylines

    s = np.linspace(0, 2 * np.pi * 4, 500 if quick else 2000)
    helix = Polylines((np.stack([np.cos(s), np.sin(s), 0.15 * s], axis=1),), (0.05 * (1 + 0.3 * np.sin(s / 2)),))
    tract = flows.tractography(60, 3000, seed=seed) if quick else flows.tractography(seed=seed)
    abc = flows.abc_streamlines(8 if quick else 32, steps=200 if quick else 400, seed=seed)
    room = flows.hotroom(40 if quick else 150, (40 if quick else 150) * 43, seed=seed)
    return {
        "tractography": (tract, [0.15, 0.25, 0.5, 1.0] if not quick else [0.25, 1.0], "mm"),
        "helix (dense)": (helix, [1e-4, 1e-3, 1e-2] if not quick else [1e-3, 1e-2], "helix radii"),
        "ABC streamlines": (abc, [1e-3, 1e-2, 3e-2] if not quick else [1e-2], "box units"),
        "HotRoom-like": (room, [2e-3, 1e-2] if not quick else [1e-2], "m"),
    }


def _row(r, tol, seconds=None) -> dict:
    row = r.row()
    row.update(tolerance=tol, info={k: v for k, v in r.info.items() if isinstance(v, (int, float, bool, str))})
    if seconds is not None:
        row["seconds"] = seconds
    return row


def run_dataset(name, polylines, tols, *, log=print) -> list[dict]:
    from tubejax import fit as F

    from tubejax.bench import fit_methods

    baselines = [fn for label, fn in fit_methods() if label not in ("fit", "Catmull-Rom all points")]
    rows = []
    base = F.catmull_rom_all(polylines)
    rows.append(_row(base, 0.0))
    for tol in tols:
        t0 = time.perf_counter()
        r = F.fit(polylines, tol)
        rows.append(_row(r, tol, time.perf_counter() - t0))
        for fn in baselines:
            rows.append(_row(fn(polylines, tol), tol))
    for row in rows:
        log(f"  {name:16s} tol {row['tolerance']:<8.3g} {row['method']:32s} segments {row['segments']:6d} nodes {row['nodes']:6d}  "
            f"max dist {row['max_distance']:.4g}  rms {row['rms_distance']:.3g}  max dr {row['max_radius_error']:.3g}  above {row['points_above']}  {row['seconds']:.2f} s")
    return rows


def _git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _versions() -> dict:
    import jax
    import scipy

    return dict(python=platform.python_version(), numpy=np.__version__, jax=jax.__version__, scipy=scipy.__version__, platform=platform.platform(), device=str(jax.devices()[0]))


def main(*, seed: int = 0, quick: bool = False, out=None, figure=FIGURE) -> dict:
    """Run everything (the fitter and its measurement are numpy: nothing to compile)."""
    from tubejax.io import atomic_write

    out = Path(out) if out else DEFAULT_OUT
    data = datasets(seed, quick)
    config = dict(quick=quick, tolerances={k: v[1] for k, v in data.items()}, units={k: v[2] for k, v in data.items()})
    result = dict(config=config, seed=seed, git_revision=_git_revision(), versions=_versions())
    from tubejax.bench import bench_fit_set

    result["benchmark"] = bench_fit_set("tractography", data["tractography"][0], 0.25)
    result["datasets"] = {}
    for name, (pl, tols, _) in data.items():
        result["datasets"][name] = dict(tubes=len(pl), points=pl.num_points, rows=run_dataset(name, pl, tols))
    with atomic_write(out, "w") as fh:
        json.dump(result, fh, indent=2)
    print(f"wrote {out}")
    if figure:
        print(f"wrote {plot(out, figure)}")
    return result


STYLE = {
    "fit": dict(color="C3", marker="o", label="tubejax fit (least squares + split/prune)"),
    "RDP + catmull-rom": dict(color="C0", marker="s", label="RDP + Catmull-Rom"),
    "scipy splprep": dict(color="C2", marker="^", label="scipy splprep"),
    "DIPY compress_streamlines (linear)": dict(color="C4", marker="D", label="DIPY compress_streamlines (linear)"),
    "catmull-rom (every m-th point)": dict(color="C1", marker="v", label="Catmull-Rom, every m-th point"),
}


def plot(json_path, png_path) -> Path:
    """Segments against achieved max error, one panel per data set, from the JSON only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tubejax.io import atomic_write

    res = json.loads(Path(json_path).read_text())
    names = list(res["datasets"])
    cols = 2 if len(names) > 1 else 1
    nrows = -(-len(names) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 3.9 * nrows), squeeze=False)
    above = 0
    for ax, name in zip(axes.flat, names):
        rows = res["datasets"][name]["rows"]
        above += sum(r["points_above"] > 0 for r in rows if r["tolerance"] > 0)  # the tolerance-0 row is the error-0 reference (rounding 1e-14)
        tols = sorted({r["tolerance"] for r in rows if r["tolerance"] > 0})
        lo = 10 ** np.floor(np.log10(min(tols)) - 1.3)  # errors below are drawn at this edge (exact results)
        for method, st in STYLE.items():
            pts = sorted((max(r["max_distance"], lo), r["segments"]) for r in rows if r["method"] == method)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], ls="-", ms=6, **st)
        for t in tols:
            ax.axvline(t, color="0.6", lw=0.8, ls=":", zorder=0)
        allpts = [r for r in rows if r["method"].startswith("catmull-rom (all")]
        if allpts:
            ax.axhline(allpts[0]["segments"], color="k", ls="--", lw=1, label="Catmull-Rom through every point (error 0)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        # Whole decades around the tolerances asked, so that the ticks stay readable.
        errs = [r["max_distance"] for r in rows if r["max_distance"] > lo] + tols
        ax.set_xlim(lo, 10 ** np.ceil(np.log10(max(errs)) + 0.05))
        unit = res["config"]["units"].get(name, "")
        ax.set_xlabel(f"max distance of input points to the curve [{unit}]", fontsize=8)
        ax.set_ylabel("segments (all points within tolerance)", fontsize=8)
        ax.set_title(f"{name}: {res['datasets'][name]['tubes']} tubes, {res['datasets'][name]['points']} points", fontsize=9)
        ax.grid(True, which="major", alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    status = "every result within its tolerance" if above == 0 else f"{above} results ABOVE their tolerance"
    mode = "quick sizes" if res["config"].get("quick") else "full sizes"
    fig.suptitle(f"Segments needed for an error bound ({mode}; dotted: tolerances asked; {status})", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    png_path = Path(png_path)
    with atomic_write(png_path) as fh:
        fig.savefig(fh, format="png", dpi=130)
    plt.close(fig)
    return png_path


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes (CI)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help=f"JSON path (default {DEFAULT_OUT.relative_to(ROOT)})")
    a = ap.parse_args()
    main(seed=a.seed, quick=a.quick, out=a.out)
