"""Shared bits of the experiment scripts: run metadata, JSON and figure output, the common
command-line options."""

from __future__ import annotations

import json
import platform
import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "out"
FIGS = HERE.parent / "paper_figs"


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
    }


def write_json(name: str, payload: dict, path=None) -> Path:
    from tubejax.io import atomic_write

    path = Path(path) if path else OUT / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload, indent=1, default=float)
    with atomic_write(path, "w") as f:
        f.write(text)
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


def parser(doc: str):
    """An argument parser with the options every experiment takes: --quick, --seed, --out."""
    import argparse

    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes (CI)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="output JSON (default experiments/out/<name>.json)")
    return ap
