"""Docs pages generated from the results of record.

A page in `docs/` holds generated blocks::

    <!-- tubejax:begin SCRIPT.BLOCK (COMMAND) -->
    ...
    <!-- tubejax:end SCRIPT.BLOCK -->

each marker at the start of its line (so an indented example like this one is none). The
text between the markers is what the formatter `BLOCK` of `experiments/SCRIPT.py` (a
function marked with `@block("BLOCK")`) makes of the JSON of record `docs/data/DATA.json`
(DATA is SCRIPT unless the formatter names another). COMMAND is the command that wrote that
JSON; a JSON written with `--record` stores its command, and the two must agree.

1. `find_blocks(text, page)`: the blocks of a page; malformed markers raise `ValueError`.
2. `render(blk)`: one block's text from its formatter and JSON.
3. `regenerate(pages, data=..., check=...)`: rewrite the pages whose blocks are stale
   (atomically), or only list them.
4. `table(header, rows)`, `num(x)`, `count(n)`, `load_range(data)`: what the formatters share.

`write_json` in `_common.py` calls `regenerate(data=name)` after writing a JSON of record;
`python experiments/docs.py [--check]` does it for every page.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
DOCS = HERE.parent / "docs"
DATA = DOCS / "data"

_BEGIN = re.compile(r"<!-- tubejax:begin (?P<name>\S+) \((?P<command>[^\n]*)\) -->\n")
_END = re.compile(r"<!-- tubejax:end (?P<name>\S+) -->")
_ANY = re.compile(r"^<!-- tubejax:(?P<kind>\w+)\b[^\n]*", re.M)  # markers start a line: an indented or inline example is no marker
_NAME = re.compile(r"[A-Za-z_]\w*\.[A-Za-z_]\w*")


@dataclass(frozen=True)
class Block:
    """One generated block: `text[start:stop]` is its body (between the marker lines)."""

    page: str
    name: str
    command: str
    start: int
    stop: int

    @property
    def script(self) -> str:
        return self.name.split(".")[0]

    @property
    def key(self) -> str:
        return self.name.split(".")[1]


def block(key: str, data: str | None = None):
    """Mark a function `(data: dict) -> str` as the formatter of block `SCRIPT.key`, drawn from
    `docs/data/<data or SCRIPT>.json`. A mark, not a registry: a module imported twice (as
    `_x` and `experiments._x`) still gives one formatter."""

    def mark(fn):
        fn.docs_block = (key, data)
        return fn

    return mark


def find_blocks(text: str, page: str) -> list[Block]:
    """The generated blocks of a page, in order. Raises `ValueError` naming the page and the
    block for a marker that is not closed, closed with another name, nested, unopened,
    repeated or not of the form above."""
    out, open_, names = [], None, set()
    for m in _ANY.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        where = f"{page}:{line}"
        if m.group("kind") == "begin":
            b = _BEGIN.match(text, m.start())
            if not b or not _NAME.fullmatch(b.group("name")):
                raise ValueError(f"{where}: malformed begin marker {m.group(0)!r} (want '<!-- tubejax:begin SCRIPT.BLOCK (COMMAND) -->' on its own line)")
            if open_:
                raise ValueError(f"{where}: block {b.group('name')!r} begins inside block {open_[0]!r}")
            if b.group("name") in names:
                raise ValueError(f"{where}: block {b.group('name')!r} appears twice in the page")
            open_ = (b.group("name"), b.group("command"), b.end())
        elif m.group("kind") == "end":
            e = _END.match(text, m.start())
            if not e:
                raise ValueError(f"{where}: malformed end marker {m.group(0)!r}")
            if not open_:
                raise ValueError(f"{where}: end of block {e.group('name')!r} that never began")
            if e.group("name") != open_[0]:
                raise ValueError(f"{where}: block {open_[0]!r} ends with the end marker of {e.group('name')!r}")
            out.append(Block(page, open_[0], open_[1], open_[2], m.start()))
            names.add(open_[0])
            open_ = None
        else:
            raise ValueError(f"{where}: unknown marker {m.group(0)!r}")
    if open_:
        raise ValueError(f"{page}: block {open_[0]!r} is never closed")
    return out


def replace_blocks(text: str, bodies: dict[tuple[int, int], str]) -> str:
    """`text` with each span `(start, stop)` replaced by its new body; the rest byte for byte."""
    parts, pos = [], 0
    for (start, stop), body in sorted(bodies.items()):
        parts += [text[pos:start], body]
        pos = stop
    return "".join(parts) + text[pos:]


@functools.cache
def formatters(script: str) -> dict:
    """`{key: (function, data name)}` of `experiments/<script>.py`."""
    path = HERE / f"{script}.py"
    if not path.is_file():
        raise ValueError(f"no experiment {path.relative_to(HERE.parent)} for its docs blocks")
    for p in (str(HERE), str(HERE.parent)):  # the experiments import `_common` both ways
        if p not in sys.path:
            sys.path.insert(0, p)
    spec = importlib.util.spec_from_file_location(f"experiments.{script}", path)
    module = sys.modules.get(spec.name)
    if module is None or getattr(module, "__file__", None) != str(path):
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
    found = {}
    for fn in vars(module).values():
        if callable(fn) and hasattr(fn, "docs_block"):
            key, data = fn.docs_block
            found[key] = (fn, data or script)
    return found


def formatter(blk: Block):
    """`(function, data name)` of a block."""
    found = formatters(blk.script)
    if blk.key not in found:
        raise ValueError(f"{blk.page}: block {blk.name!r}: experiments/{blk.script}.py has no formatter {blk.key!r} (it has {sorted(found)})")
    return found[blk.key]


def render(blk: Block, data_dir: Path = DATA) -> str:
    """The body of a block from its JSON of record (ends with one newline)."""
    fn, name = formatter(blk)
    path = Path(data_dir) / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"{blk.page}: block {blk.name!r}: its JSON of record {path} is missing (run `{blk.command}`)")
    data = json.loads(path.read_text())
    if "command" in data and data["command"] != blk.command:
        raise ValueError(f"{blk.page}: block {blk.name!r} names the command `{blk.command}` but {path.name} was written by `{data['command']}`")
    return fn(data).strip("\n") + "\n"


def regenerate(pages=None, *, data: str | None = None, check: bool = False, data_dir: Path = DATA) -> list[str]:
    """Bring the generated blocks of `pages` (default `docs/*.md`), only those drawn from
    `docs/data/<data>.json` if given, up to date with their JSON. Returns the stale blocks as
    'page: name' (check) or the pages rewritten; a page is rewritten atomically and only if a
    block changed. A block that cannot be rendered (no JSON, no formatter, another command)
    leaves its page's other blocks to be done and raises `ValueError` naming them all at the end."""
    from tubejax.io import atomic_write

    done, errors = [], []
    for page in sorted(pages or DOCS.glob("*.md")):
        page = Path(page)
        text = page.read_bytes().decode("utf-8")  # no newline translation: the rest stays byte for byte
        label = page.name
        bodies = {}
        for blk in find_blocks(text, label):
            if data and formatter(blk)[1] != data:
                continue
            try:
                body = render(blk, data_dir)
            except ValueError as e:  # the other blocks still get done
                errors.append(str(e))
                continue
            if body != text[blk.start : blk.stop]:
                bodies[(blk.start, blk.stop)] = body
                if check:
                    done.append(f"{label}: {blk.name}")
        if bodies and not check:
            with atomic_write(page, "wb") as fh:
                fh.write(replace_blocks(text, bodies).encode("utf-8"))
            done.append(str(page))
    if errors:
        raise ValueError("\n".join(errors))
    return done


def num(x, digits: int = 2) -> str:
    """`x` to `digits` significant digits: 0.037, 7.0, 1234, 2.2e-5, 1.6e5."""
    x = float(x)
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    e = math.floor(math.log10(abs(x)))
    if -3 <= e < 4:
        return f"{x:.{max(digits - 1 - e, 0)}f}"
    mantissa, exp = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exp)}"


def count(n) -> str:
    """An integer with thousands separators: 1,309."""
    return f"{int(n):,}"


def table(header, rows) -> str:
    """A markdown table; cells are formatted already."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def load_range(data: dict) -> str:
    """The run's load average (1-minute) from start to end, e.g. '2.1 to 3.4'."""
    ends = [v[0] if isinstance(v, list) else v for v in (data.get("load_average_start"), data.get("load_average_end")) if v is not None]
    if not ends:
        return "not recorded"
    lo, hi = min(ends), max(ends)
    return f"{lo:.1f}" if round(lo, 1) == round(hi, 1) else f"{lo:.1f} to {hi:.1f}"
