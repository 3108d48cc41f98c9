"""Regenerate the generated blocks of the docs pages from the committed JSON of record.

    python experiments/docs.py [--check] [PAGE ...]

Every `<!-- tubejax:begin SCRIPT.BLOCK (COMMAND) -->` block of `docs/*.md` (or of the pages
given) is rewritten from `docs/data/*.json` by its formatter in `experiments/SCRIPT.py`; no
experiment runs. `--check` rewrites nothing and exits 1 listing the stale blocks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _docs import regenerate  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pages", nargs="*", type=Path, help="pages (default docs/*.md)")
    ap.add_argument("--check", action="store_true", help="list the stale blocks and exit 1 if there are any")
    a = ap.parse_args(argv)
    try:
        done = regenerate(a.pages or None, check=a.check)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for line in done:
        print(("stale: " if a.check else "regenerated ") + line)
    return 1 if a.check and done else 0


if __name__ == "__main__":
    sys.exit(main())
