"""Notebooks run top to bottom, and each .ipynb matches its py:percent source."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "notebooks"))
from make_notebooks import to_ipynb  # noqa: E402

SOURCES = sorted((ROOT / "notebooks").glob("[0-9]*.py"))


@pytest.mark.parametrize("src", SOURCES, ids=[s.name for s in SOURCES])
def test_notebook_runs_and_is_in_sync(src):
    nb = src.with_suffix(".ipynb")
    assert nb.exists(), f"run python notebooks/make_notebooks.py to build {nb.name}"
    assert json.loads(nb.read_text()) == to_ipynb(src), f"{nb.name} is stale: run python notebooks/make_notebooks.py"
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, str(src)], capture_output=True, text=True, timeout=900, env=env, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
