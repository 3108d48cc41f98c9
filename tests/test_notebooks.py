"""Notebooks run top to bottom, each .ipynb holds its source's cells, and it is stored
executed: outputs of every code cell, figures, no error."""

import os
import subprocess
import sys
from pathlib import Path

import jupytext
import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "notebooks"))
from make_notebooks import sources  # noqa: E402

SOURCES = sorted((ROOT / "notebooks").glob("[0-9]*.py"))
PRIVATE = ("from tubejax._", "import tubejax._", "tubejax.methods._", "tubejax.study._", "tubejax.fit._", "tubejax.gl._")


@pytest.mark.parametrize("src", SOURCES, ids=[s.stem for s in SOURCES])
def test_notebook_is_its_source_executed(src):
    nb_path = src.with_suffix(".ipynb")
    assert nb_path.exists(), f"run python notebooks/make_notebooks.py {src.stem}"
    nb = nbformat.read(nb_path, as_version=4)
    assert sources(nb) == sources(jupytext.read(src)), f"{nb_path.name} is stale: run python notebooks/make_notebooks.py {src.stem}"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.execution_count for c in code), f"{nb_path.name} is stored unexecuted"
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors, errors[0].get("evalue")
    assert any("image/png" in o.get("data", {}) for c in code for o in c.outputs), f"{nb_path.name} stores no figure"


@pytest.mark.parametrize("src", SOURCES, ids=[s.stem for s in SOURCES])
def test_notebook_uses_the_public_api_only(src):
    text = src.read_text()
    assert not [p for p in PRIVATE if p in text], f"{src.name} imports a private module"


#: Notebooks whose run takes over 40 s from a cold compilation cache on 2 cores (50 to 115 s):
#: their runs are `slow` (`pytest -m slow`), so the default suite stays within its 10 minutes;
#: the others run by default. Every notebook's stored outputs are checked above either way.
LONG = {"01_intersection_tour", "02_root_claims", "03_methods", "05_rendering"}


@pytest.mark.parametrize("src", [pytest.param(s, marks=pytest.mark.slow) if s.stem in LONG else s for s in SOURCES], ids=[s.stem for s in SOURCES])
def test_notebook_runs(src):
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, str(src)], capture_output=True, text=True, timeout=900, env=env, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
