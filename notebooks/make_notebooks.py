"""Build the .ipynb notebooks from their py:percent sources (`# %%` cells), so the sources
stay diffable and the tests can run them as scripts. Usage: python notebooks/make_notebooks.py"""

import json
import sys
from pathlib import Path

HERE = Path(__file__).parent


def cells(text: str):
    out, kind, buf = [], "code", []
    for line in text.splitlines():
        if line.startswith("# %%"):
            if any(s.strip() for s in buf):
                out.append((kind, buf))
            kind, buf = ("markdown" if "[markdown]" in line else "code"), []
        else:
            buf.append(line[2:] if kind == "markdown" and line.startswith("# ") else ("" if kind == "markdown" and line == "#" else line))
    if any(s.strip() for s in buf):
        out.append((kind, buf))
    return out


def to_ipynb(src: Path) -> dict:
    nb_cells = []
    for kind, lines in cells(src.read_text()):
        source = [s + "\n" for s in lines]
        if source:
            source[-1] = source[-1].rstrip("\n")
        cell = {"cell_type": kind, "metadata": {}, "source": source}
        if kind == "code":
            cell.update(execution_count=None, outputs=[])
        nb_cells.append(cell)
    return {
        "cells": nb_cells,
        "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"}, "language_info": {"name": "python"}},
        "nbformat": 4,
        "nbformat_minor": 5,
    }


def main() -> int:
    for src in sorted(HERE.glob("[0-9]*.py")):
        dst = src.with_suffix(".ipynb")
        dst.write_text(json.dumps(to_ipynb(src), indent=1) + "\n")
        print(f"wrote {dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
