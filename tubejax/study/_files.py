"""Case-file counting (the `--cases` interface) and run provenance for the JSON reports."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

from ._cases import load_cases
from ._certified import count_cases, require_x64
from ._tally import case_json


def count_case_file(path, detail: bool = False) -> dict:
    """Certified counts for every case of a case file.

    Returns `{"cases": [{"intervals": [{"t0", "t1", "stationary_points"}, ...]}, ...]}`:
    per case every maximal interval of [0, 1] where g > 0, in order, with the number of
    stationary points of f = h - sqrt(g) inside it. With `detail`, each interval lists all
    counted functions (front/back f', f'', f''') and the kinds of their roots instead.
    """
    require_x64()
    cases = load_cases(path)
    results = count_cases(cases.origin, cases.direction, cases.control, cases.control_radius)
    return {"cases": [case_json(r, detail) for r in results]}


def provenance() -> dict:
    """Git revision, package versions and machine, for experiment and study reports."""
    import jax
    import numpy as np

    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10).stdout.strip() or "unknown"
        dirty = bool(subprocess.run(["git", "status", "--porcelain"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        rev, dirty = "unknown", None
    versions = {"python": platform.python_version(), "jax": jax.__version__, "numpy": np.__version__}
    try:
        import flint

        versions["python-flint"] = flint.__version__
    except ImportError:
        versions["python-flint"] = None
    from .. import __version__

    versions["tubejax"] = __version__
    return {
        "git_revision": rev,
        "git_dirty": dirty,
        "versions": versions,
        "devices": [str(d) for d in jax.devices()],
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
    }
