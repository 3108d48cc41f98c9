"""Build the .ipynb notebooks from their py:percent sources (`# %%` cells, read by jupytext)
and execute them (nbclient), so each notebook opens with its figures, printed results and
widget state, while the sources stay diffable and the tests can run them as scripts.

Usage: python notebooks/make_notebooks.py [NAME ...]   (default: every notebook)"""

import sys
from pathlib import Path

import jupytext
import nbformat

HERE = Path(__file__).resolve().parent
KERNELSPEC = {"display_name": "Python 3", "language": "python", "name": "python3"}


def sources(nb) -> list[tuple[str, str]]:
    """(cell type, source) of every cell: what must match between a source and its notebook."""
    return [(c.cell_type, c.source) for c in nb.cells]


def build(src: Path, timeout: int = 1800):
    """The notebook of `src`, executed from the repository root (as the tests run it)."""
    from nbclient import NotebookClient  # the `notebooks` extra; the tests need only `sources`

    nb = jupytext.read(src)
    nb.metadata["kernelspec"] = KERNELSPEC
    nb.metadata.pop("jupytext", None)  # the pairing lives in this script, not in each file
    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(HERE.parent)}}, store_widget_state=True).execute()
    return nb


def main(names) -> int:
    from tubejax.io import atomic_write

    srcs = [HERE / (n if n.endswith(".py") else n + ".py") for n in names] or sorted(HERE.glob("[0-9]*.py"))
    for src in srcs:
        nb = build(src)
        with atomic_write(src.with_suffix(".ipynb"), "w") as f:
            nbformat.write(nb, f)
        print(f"wrote {src.with_suffix('.ipynb').name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
