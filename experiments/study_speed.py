"""Speed of the root study against an earlier revision, interleaved on the same cases.

    python experiments/study_speed.py [--cases 1048576] [--before 077e959] [--workers 2] [--rounds 1]

Per round, three runs of `tubejax study roots --count CASES` in fresh folders, one after
the other: "before" (the package at `--before`, exported with `git archive` into a temporary
folder, one process, as the 1e8 run ran), "now" (this checkout, one process) and
"now_workers" (this checkout, `--workers W`). Each is timed by wall clock and by the CPU
seconds of its process tree (user + sys, children included); the chunk records of every
run must equal those of "before" but for their `wall_s` (else the script fails). Writes
experiments/out/study_speed.json (config, load averages, git revision, figures) and prints
the rates, their ratios to "before" and the 1e8 projections (from the measured rate; a
projection, not a run).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "out" / "study_speed.json"
BEFORE = "077e959"


def export(rev: str, into: Path) -> Path:
    """The package (tubejax/, glsl/) at git revision `rev`, unpacked into `into`."""
    archive = subprocess.run(["git", "archive", rev, "tubejax", "glsl"], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def timed_run(pythonpath: Path, cases: int, folder: Path, workers: int) -> dict:
    """One study run of the CLI: wall and CPU seconds, load before and after, its records."""
    env = dict(os.environ, PYTHONPATH=str(pythonpath))
    cmd = [sys.executable, "-m", "tubejax", "study", "roots", "--count", str(cases), "--out", str(folder), "--progress", "off"]
    cmd += ["--workers", str(workers)] if workers > 1 else []
    load0 = os.getloadavg()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # From the temporary folder: `python -m` puts the working directory first on sys.path.
    subprocess.run(cmd, env=env, cwd=folder.parent, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    records = [json.loads(line) for line in (folder / "chunks.jsonl").read_text().splitlines()]
    return {"workers": workers, "wall_s": wall, "cpu_s": cpu, "cases_per_s": cases / wall, "cases_per_cpu_s": cases / cpu, "load_before": load0, "load_after": os.getloadavg(), "records": records}


def strip(records: list) -> list:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def main(*, cases: int, before: str, workers: int, rounds: int) -> dict:
    out = {"config": {"cases": cases, "before": before, "workers": workers, "rounds": rounds}, "cpu_count": os.cpu_count(), "rounds": []}
    out["git_revision"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="study_speed_") as tmp:
        tmp = Path(tmp)
        (tmp / "before").mkdir()
        old = export(before, tmp / "before")
        for k in range(rounds):
            runs = {}
            for name, path, w in (("before", old, 1), ("now", ROOT, 1), ("now_workers", ROOT, workers)):
                runs[name] = timed_run(path, cases, tmp / f"{name}_{k}", w)
                print(f"round {k} {name}: {runs[name]['cases_per_s']:,.0f} cases/s wall, {runs[name]['cases_per_cpu_s']:,.0f} cases per CPU second, load {runs[name]['load_before'][0]:.1f}", flush=True)
            ref = strip(runs["before"]["records"])
            for name, r in runs.items():
                if strip(r.pop("records")) != ref:
                    raise SystemExit(f"round {k}: the chunk records of {name!r} differ from those of 'before'")
            out["rounds"].append(runs)
    best = {name: max(r[name]["cases_per_s"] for r in out["rounds"]) for name in ("before", "now", "now_workers")}
    best_cpu = {name: max(r[name]["cases_per_cpu_s"] for r in out["rounds"]) for name in ("before", "now", "now_workers")}
    out["summary"] = {
        "identical_records": True,
        "best_cases_per_s": best,
        "ratio_to_before_wall": {n: best[n] / best["before"] for n in best},
        "ratio_to_before_cpu": {n: best_cpu[n] / best_cpu["before"] for n in best_cpu},
        "projected_1e8_hours_at_measured_rate": {n: 1e8 / best[n] / 3600 for n in best},
        "projected_1e8_hours_all_cores_busy": {n: 1e8 / (best_cpu[n] * os.cpu_count()) / 3600 for n in best_cpu},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(ROOT))
    from tubejax.io import atomic_write

    with atomic_write(OUT, "w") as fh:
        json.dump(out, fh, indent=1)
    print(json.dumps(out["summary"], indent=1))
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=1_048_576, help="cases per run (16 chunks of 65,536 by default)")
    ap.add_argument("--before", default=BEFORE, help="git revision to compare with")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=1)
    a = ap.parse_args()
    main(cases=a.cases, before=a.before, workers=a.workers, rounds=a.rounds)
