"""Shared bits of the experiment scripts: run metadata, JSON and figure output, the common
command-line options."""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "out"
FIGS = ROOT / "paper_figs"
DATA = ROOT / "docs" / "data"  # results of record: committed, the docs pages are generated from them


def metadata(config: dict, seed: int) -> dict:
    import jax
    import numpy as np

    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        rev = "unknown"
    return {
        "config": config,
        "seed": seed,
        "git_revision": rev,
        "versions": {"python": platform.python_version(), "jax": jax.__version__, "numpy": np.__version__},
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "load_average_start": list(os.getloadavg()),
    }


def command_line() -> str:
    """This process's command line as a user types it from the repository root."""
    script = Path(sys.argv[0]).resolve()
    head = ["python", str(script.relative_to(ROOT))] if script.is_relative_to(ROOT) else ["python", sys.argv[0]]
    return shlex.join([*head, *sys.argv[1:]])


def out_path(args, name: str):
    """Where `--record` / `--out` send the JSON: `docs/data/<name>.json` for a result of record,
    else `--out` (None: the experiment's default under `experiments/out/`)."""
    if getattr(args, "record", False):
        if args.out:
            raise SystemExit("error: --record writes docs/data/%s.json; drop --out" % name)
        return DATA / f"{name}.json"
    return args.out


def write_json(name: str, payload: dict, path=None) -> Path:
    """Write the run's JSON atomically. A JSON of record (a path in `docs/data/`) also gets the
    command line and the load average at the end, and regenerates the docs blocks drawn from it."""
    from tubejax.io import atomic_write

    path = Path(path) if path else OUT / f"{name}.json"
    record = path.resolve().parent == DATA
    if record:
        payload = {"load_average_end": list(os.getloadavg()), **payload, "command": command_line()}
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload, indent=1, default=float)
    with atomic_write(path, "w") as f:
        f.write(text)
    if record:
        if __package__:
            from ._docs import regenerate
        else:
            from _docs import regenerate

        try:
            for page in regenerate(data=path.stem):
                print("regenerated", page)
        except ValueError as e:  # the result is kept; the pages wait for `python experiments/docs.py`
            print(f"error: the docs blocks of {path.name} are not regenerated: {e}", file=sys.stderr)
    return path


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Write a matplotlib figure atomically (a half-written PNG never replaces the old one)
    and close it."""
    import matplotlib.pyplot as plt

    from tubejax.io import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format=path.suffix.lstrip(".") or "png", dpi=dpi)
    plt.close(fig)
    return path


def parser(doc: str, record: bool = False):
    """An argument parser with the options every experiment takes: --quick, --seed, --out, and
    --record where the experiment sends `out_path(args, name)` to `write_json`."""
    import argparse

    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes (CI)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="output JSON (default experiments/out/<name>.json)")
    if record:
        ap.add_argument("--record", action="store_true", help="write the result of record, docs/data/<name>.json, and regenerate the docs blocks drawn from it")
    return ap
