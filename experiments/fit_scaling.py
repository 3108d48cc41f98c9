"""Fitting time and node counts against input points, 1e3 to 1e6 streamlines, at 0.25 mm.

Per size N (synthetic whole-brain-like tractograms, `tubejax.flows.tractogram_chunks`,
30-90 mm streamlines in 2 mm steps, seed 0):

1. the `.trk` file (`flows.write_tractogram`, streamed) in `--data`, written once;
2. the fitter through the command line, in a subprocess so that its peak memory is its own:
   `tubejax fit FILE --tol 0.25 --out ... --report fit_N.json --work ...` (resumable: a
   stopped run continues from its chunk files; a size whose report exists is not rerun);
3. DIPY's `compress_streamlines` on the whole file, chunk by chunk (its time alone, and the
   points it keeps);
4. on a random subset of at most `SUBSET` streamlines, every method in this process, each
   result measured by the same `tubejax.fit.measure` definitions (`tubejax.bench.bench_fit_set`):
   splprep and RDP are too slow for the whole file at the large sizes, so their knots and
   time for the whole file are extrapolated from the subset (per point), and marked so.

Plus the fornix (DIPY's bundled 300 streamlines) with every method, the noisy case
(`noise_case`: clean, noisy, noisy with `--smooth`), the fitter before this branch's work
against now in this process (`before_after`: the package at `BEFORE` extracted by `git
archive` into a temporary folder and imported under another name, interleaved, best of 3)
and the command line with one worker process against the default (`workers_case`). Writes
`experiments/out/fit_scaling.json` after every size (a stopped run resumes) and draws
`paper_figs/fit_scaling.png` from that JSON only (`plot`).

    python experiments/fit_scaling.py [--quick] [--data /tmp/tubejax-fit-scaling] [--sizes 1000,10000]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from _common import FIGS, OUT, metadata, parser, save_figure, write_json  # noqa: E402

NAME = "fit_scaling"
FIGURE = FIGS / f"{NAME}.png"
TOL = 0.25
SIZES = (1_000, 10_000, 100_000, 1_000_000)
QUICK_SIZES = (1_000, 10_000)
SUBSET = 1_000
CHUNK = 10_000
#: The fitter before the throughput work (main's merge of the numpy fitter).
BEFORE = "387b684"
#: Streamlines of the file `workers_case` fits, and per chunk there (10 chunks: the workers
#: have chunks to share, and each chunk is large against a worker's start-up, about 2 CPU
#: seconds of imports).
WORKERS_SIZE = 100_000
WORKERS_CHUNK = CHUNK


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def _run_cli(cmd: list) -> tuple[subprocess.CompletedProcess, float, float]:
    """Run a `tubejax fit` command line: (the process, its wall seconds, the CPU seconds of
    it and its worker processes: user + system, from `getrusage` of the children)."""
    import resource

    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode not in (0, 3):
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr[-2000:]}")
    return p, wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def cli_fit(data: Path, n: int, reports: Path) -> dict:
    """The fitter on the size-n file through `tubejax fit` (subprocess); its JSON report."""
    report = reports / f"fit_{n}.json"
    if report.exists():
        return _load(report)
    cmd = [sys.executable, "-m", "tubejax", "fit", str(data / f"synthetic_{n}.trk"), "--tol", str(TOL), "--out", str(data / f"fit_{n}.npz"), "--report", str(report), "--work", str(data / f"fit_{n}.parts"), "--progress", "off"]
    p, wall, cpu = _run_cli(cmd)
    rep = _load(report)
    rep.update(subprocess_wall_s=wall, cpu_seconds=cpu, points_per_cpu_second=rep["input_points"] / cpu)
    rep["stdout"] = p.stdout.strip()
    rep["warnings"] = [line for line in p.stderr.splitlines() if line.startswith("warning:")]
    return rep


def dipy_whole(path: Path) -> dict:
    """DIPY's compress_streamlines over the whole file, chunk by chunk: its time alone."""
    from dipy.tracking.streamlinespeed import compress_streamlines

    from tubejax.fit import read_chunks

    seconds = kept = points = streamlines = 0
    for pl in read_chunks(path, CHUNK):
        t0 = time.perf_counter()
        out = compress_streamlines(list(pl.points), tol_error=TOL, max_segment_length=np.inf)
        seconds += time.perf_counter() - t0
        kept += sum(len(c) for c in out)
        points += pl.num_points
        streamlines += len(pl)
    return dict(seconds=seconds, points_kept=kept, input_points=points, streamlines=streamlines, points_per_second=points / max(seconds, 1e-12))


def run_size(n: int, data: Path, reports: Path, seed: int) -> dict:
    from tubejax import flows
    from tubejax.bench import bench_fit_set
    from tubejax.fit import read_chunks

    path = data / f"synthetic_{n}.trk"
    if not path.exists():
        flows.write_tractogram(path, n, chunk=CHUNK, seed=seed)
    fit = cli_fit(data, n, reports)
    dipy = dipy_whole(path)
    # The subset: the first SUBSET streamlines of a random chunk-aligned sample.
    rng = np.random.default_rng(seed)
    first = next(read_chunks(path, CHUNK))
    sub = first.subset(np.sort(rng.choice(len(first), min(SUBSET, len(first)), replace=False)))
    subset = bench_fit_set(f"synthetic {n} (subset of {len(sub)})", sub, TOL)
    rows = subset["rows"]
    per_point = {k: dict(nodes=r["nodes"] / sub.num_points, knots=r["knots"] / sub.num_points, seconds=r["seconds"] / sub.num_points) for k, r in rows.items()}
    total = fit["input_points"]
    return dict(
        streamlines=n,
        points=total,
        fit=fit,
        dipy=dipy,
        subset=subset,
        nodes_over_dipy_points=fit["output_nodes"] / dipy["points_kept"],
        splprep_knots_extrapolated=per_point["scipy splprep"]["knots"] * total,
        splprep_seconds_extrapolated=per_point["scipy splprep"]["seconds"] * total,
        nodes_over_splprep_knots_extrapolated=fit["output_nodes"] / (per_point["scipy splprep"]["knots"] * total),
        per_point=per_point,
    )


def noise_case(data: Path, repeat: int = 2) -> dict:
    """The noisy case of issue 15: 20 tractography-like streamlines, 2,400 points, noise sigma
    0.05 mm, tolerance 0.1 mm, through `fit_file` as the command line runs it: clean input,
    noisy input (a `NoiseWarning`), noisy input with smoothing; interleaved, best of `repeat`."""
    import warnings

    from tubejax import flows
    from tubejax.fit import NoiseWarning
    from tubejax.fit import fit_file
    from tubejax.io import save_polylines

    cases = {"clean": (0.0, False), "noisy": (0.05, False), "noisy --smooth": (0.05, True)}
    rows = {k: dict(seconds=np.inf) for k in cases}
    for _ in range(repeat):
        for name, (sigma, smooth) in cases.items():
            src = data / f"noise_{sigma}.csv"
            if not src.exists():
                save_polylines(src, flows.tractography(20, 2400, noise=sigma, seed=1))
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", NoiseWarning)
                t0 = time.perf_counter()
                tot = fit_file(src, data / "noise_out.npz", 0.1, smooth=smooth, progress=False)
                sec = time.perf_counter() - t0
            if sec < rows[name]["seconds"]:
                rows[name] = dict(seconds=sec, nodes=tot.nodes, input_points=tot.input_points, max_distance=tot.max_distance, points_above=tot.points_above,
                                  noisy_tubes=tot.noisy_tubes, warnings=[str(w.message) for w in caught if issubclass(w.category, NoiseWarning)])
    for r in rows.values():
        r["ratio_to_clean"] = r["seconds"] / rows["clean"]["seconds"]
    return rows


def _before_package(commit: str = BEFORE):
    """The `tubejax` package at `commit`, imported as `tubejax_before` from a temporary
    folder (its imports are relative, so it is self-contained)."""
    import importlib
    import io
    import tarfile
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="tubejax-before-"))
    tar = subprocess.run(["git", "archive", commit, "tubejax"], cwd=ROOT, capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(folder, filter="data")
    (folder / "tubejax").rename(folder / "tubejax_before")
    sys.path.insert(0, str(folder))
    return importlib.import_module("tubejax_before.fit"), importlib.import_module("tubejax_before._polylines")


def before_after(sets: dict, repeat: int = 3) -> dict:
    """`fit` at `TOL` before (`BEFORE`) and now, single process, on each polyline set:
    interleaved, best of `repeat`; nodes and the largest distance of each."""
    import warnings

    from tubejax.fit import fit

    old_fit, old_pl = _before_package()
    out = {}
    for name, pl in sets.items():
        old_input = old_pl.Polylines(pl.points, pl.radius, pl.value)
        best = {"before": np.inf, "now": np.inf}
        res = {}
        for _ in range(repeat):
            for label, fn, arg in (("before", old_fit.fit, old_input), ("now", fit, pl)):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    t0 = time.perf_counter()
                    r = fn(arg, TOL)
                    sec = time.perf_counter() - t0
                best[label] = min(best[label], sec)
                res[label] = r
        out[name] = dict(
            points=pl.num_points,
            **{f"{k}_seconds": best[k] for k in best},
            **{f"{k}_points_per_second": pl.num_points / best[k] for k in best},
            **{f"{k}_nodes": int(np.sum(res[k].nodes_per_tube)) for k in res},
            **{f"{k}_max_distance": float(max(np.max(d) for d in res[k].distance)) for k in res},
            **{f"{k}_within_tolerance": bool(res[k].within_tolerance) for k in res},
            speedup=best["before"] / best["now"],
            load_average=list(os.getloadavg()),
        )
        r = out[name]
        print(f"  before/after, {name}: {r['before_points_per_second']:.3g} -> {r['now_points_per_second']:.3g} points/s ({r['speedup']:.1f}x), "
              f"nodes {r['before_nodes']} -> {r['now_nodes']}, max distance {r['before_max_distance']:.4g} -> {r['now_max_distance']:.4g}", flush=True)
    return out


def workers_case(data: Path, reports: Path, seed: int, n: int = WORKERS_SIZE, repeat: int = 1) -> dict:
    """`tubejax fit` on the size-n file in chunks of `WORKERS_CHUNK` streamlines with
    `--workers 1` and with the default (the CPUs available), each a subprocess; interleaved,
    best of `repeat` by total wall time, with the CPU seconds of that run."""
    from tubejax import flows
    from tubejax.fit import default_workers

    path = data / f"synthetic_{n}.trk"
    if not path.exists():
        flows.write_tractogram(path, n, chunk=CHUNK, seed=seed)
    rows = {}
    for _ in range(repeat):
        for workers in (1, default_workers()):
            report = reports / f"workers_{n}_{workers}.json"
            cmd = [sys.executable, "-m", "tubejax", "fit", str(path), "--tol", str(TOL), "--out", str(data / f"workers_{n}.npz"), "--force", "--report", str(report), "--work", str(data / f"workers_{n}.parts"),
                   "--progress", "off", "--chunk", str(WORKERS_CHUNK), "--workers", str(workers)]
            _, wall, cpu = _run_cli(cmd)
            rep = _load(report)
            report.unlink()
            key = str(workers)
            if key not in rows or rep["seconds_total"] < rows[key]["seconds_total"]:
                rows[key] = dict(seconds_total=rep["seconds_total"], points_per_second=rep["points_per_second"], cpu_seconds=cpu, points_per_cpu_second=rep["input_points"] / cpu,
                                 output_nodes=rep["output_nodes"], peak_rss_mib=rep["peak_rss_mib"], chunks=rep["chunks"], load_average=list(os.getloadavg()))
    one, many = rows["1"], rows[str(default_workers())]  # interleaved: 1, then the default
    print(f"  workers, {n} streamlines in {one['chunks']} chunks: 1 worker {one['points_per_second']:.3g} points/s, {default_workers()} workers {many['points_per_second']:.3g} points/s "
          f"({one['seconds_total'] / many['seconds_total']:.2f}x; {one['points_per_cpu_second']:.3g} and {many['points_per_cpu_second']:.3g} points per CPU second)", flush=True)
    return dict(streamlines=n, chunk=WORKERS_CHUNK, workers=rows, speedup=one["seconds_total"] / many["seconds_total"])


def main(*, seed: int = 0, quick: bool = False, out=None, data=None, sizes=None, figure=FIGURE) -> dict:
    from tubejax.bench import bench_fit_set, fornix

    out = Path(out) if out else OUT / f"{NAME}.json"
    data = Path(data or "/tmp/tubejax-fit-scaling")
    data.mkdir(parents=True, exist_ok=True)
    reports = OUT / NAME
    reports.mkdir(parents=True, exist_ok=True)
    sizes = tuple(sizes or (QUICK_SIZES if quick else SIZES))
    config = dict(quick=quick, tolerance=TOL, sizes=list(sizes), subset=SUBSET, chunk=CHUNK, data=str(data))
    result = _load(out) if out.exists() else None
    if result is None or result.get("config", {}).get("tolerance") != TOL:
        result = dict(metadata(config, seed), sizes={})
    result["config"] = config
    if "fornix" not in result:
        fx = fornix()
        if fx is not None:
            result["fornix"] = bench_fit_set("fornix", fx, TOL)
            write_json(NAME, result, out)
    if "before_after" not in result:
        from tubejax import flows

        sets = {"synthetic tractogram (bench fit)": flows.tractogram_chunk(0, 468, seed=seed)}
        fx = fornix()
        if fx is not None:
            sets = {"fornix": fx, **sets}
        result["before_after"] = before_after(sets)
        write_json(NAME, result, out)
    if (result.get("workers", {}).get("streamlines"), result.get("workers", {}).get("chunk")) != (WORKERS_SIZE, WORKERS_CHUNK):
        result["workers"] = workers_case(data, reports, seed)
        write_json(NAME, result, out)
    if "noise" not in result:
        result["noise"] = noise_case(data)
        write_json(NAME, result, out)
        for k, r in result["noise"].items():
            print(f"  noise case, {k}: {r['seconds']:.2f} s ({r['ratio_to_clean']:.2f}x clean), {r['nodes']} nodes, max distance {r['max_distance']:.3g}, warning: {bool(r['warnings'])}")
    for n in sizes:
        if str(n) in result["sizes"]:
            continue
        print(f"--- {n} streamlines", flush=True)
        load = list(os.getloadavg())
        result["sizes"][str(n)] = run_size(n, data, reports, seed)
        result["sizes"][str(n)]["load_average"] = dict(start=load, end=list(os.getloadavg()))
        write_json(NAME, result, out)
        r = result["sizes"][str(n)]
        print(f"  fit {r['fit']['points_per_second']:.3g} points/s, {r['fit']['output_nodes']} nodes; DIPY {r['dipy']['points_kept']} points; nodes / DIPY {r['nodes_over_dipy_points']:.3f}; "
              f"nodes / splprep knots (extrapolated) {r['nodes_over_splprep_knots_extrapolated']:.3f}; peak memory {r['fit']['peak_rss_mib']:.0f} MiB", flush=True)
    print(f"wrote {out}")
    if figure:
        print(f"wrote {plot(out, figure)}")
    return result


def plot(json_path, png_path) -> Path:
    """Time and nodes against input points (log-log), from the JSON only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = json.loads(Path(json_path).read_text())
    sizes = sorted(res["sizes"].values(), key=lambda r: r["points"])
    pts = np.array([r["points"] for r in sizes], float)
    fig, (ax_t, ax_n) = plt.subplots(1, 2, figsize=(10.5, 4.2))
    ax_t.plot(pts, [r["fit"]["seconds_total"] for r in sizes], "o-", c="C3", label="tubejax fit (command line, all points measured)")
    ax_t.plot(pts, [r["dipy"]["seconds"] for r in sizes], "s-", c="C0", label="DIPY compress_streamlines (its time alone)")
    ax_t.plot(pts, [r["splprep_seconds_extrapolated"] for r in sizes], "^--", c="C2", label=f"scipy splprep (from a {res['config']['subset']}-streamline subset)")
    ax_t.set_ylabel("seconds")
    ax_n.plot(pts, [r["fit"]["output_nodes"] for r in sizes], "o-", c="C3", label="tubejax fit: nodes")
    ax_n.plot(pts, [r["dipy"]["points_kept"] for r in sizes], "s-", c="C0", label="DIPY: points kept")
    ax_n.plot(pts, [r["splprep_knots_extrapolated"] for r in sizes], "^--", c="C2", label="splprep: knots (from the subset)")
    ax_n.plot(pts, pts, ":", c="k", label="input points")
    ax_n.set_ylabel("nodes / points / knots")
    if "fornix" in res:
        f = res["fornix"]
        ax_n.plot([f["points"]], [f["rows"]["fit"]["nodes"]], "*", c="C3", ms=11, label="fornix: fit")
        ax_n.plot([f["points"]], [f["rows"]["DIPY compress_streamlines"]["nodes"]], "*", c="C0", ms=11, label="fornix: DIPY")
    for ax in (ax_t, ax_n):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("input points")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7)
    above = sum(r["fit"]["points_above_tolerance"] for r in sizes)
    fig.suptitle(f"Fitting at {res['config']['tolerance']} mm, synthetic tractograms {int(min(r['streamlines'] for r in sizes)):,} to {int(max(r['streamlines'] for r in sizes)):,} streamlines "
                 f"({'every point within tolerance' if above == 0 else f'{above} points ABOVE'}; 2 cores shared with other work)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return save_figure(fig, png_path)


if __name__ == "__main__":
    ap = parser(__doc__)
    ap.add_argument("--data", default=None, help="folder for the synthetic files and fitted outputs (default /tmp/tubejax-fit-scaling)")
    ap.add_argument("--sizes", default=None, help="comma-separated streamline counts (default: 1e3 to 1e6; --quick: 1e3, 1e4)")
    ap.add_argument("--plot-only", action="store_true", help="only draw the figure from the JSON")
    a = ap.parse_args()
    if a.plot_only:
        print(f"wrote {plot(Path(a.out) if a.out else OUT / f'{NAME}.json', FIGURE)}")
    else:
        main(seed=a.seed, quick=a.quick, out=a.out, data=a.data, sizes=[int(x) for x in a.sizes.split(",")] if a.sizes else None)
