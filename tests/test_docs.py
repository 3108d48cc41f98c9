"""The docs pages' generated blocks against their JSON of record (`experiments/_docs.py`).

No experiment runs: each block is rendered by its formatter from the committed
`docs/data/*.json` and must equal the page's text byte for byte, so a page cannot drift from
its data. The block parser and rewriter are checked on temporary pages.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import _docs  # noqa: E402

CMD = "python experiments/formats_roundtrip.py --record"
PAGES = sorted((ROOT / "docs").glob("*.md"))


def _block(name: str, body: str, command: str = CMD) -> str:
    return f"<!-- tubejax:begin {name} ({command}) -->\n{body}<!-- tubejax:end {name} -->\n"


def test_every_generated_block_matches_its_json():
    blocks = [b for page in PAGES for b in _docs.find_blocks(page.read_bytes().decode(), page.name)]
    assert len(blocks) >= 10, "the docs pages have lost their generated blocks"
    stale = [f"{b.page}: {b.name}" for b in blocks if (ROOT / "docs" / b.page).read_bytes().decode()[b.start : b.stop] != _docs.render(b)]
    assert stale == [], "stale blocks (run `python experiments/docs.py`): " + ", ".join(stale)
    assert _docs.regenerate(check=True) == []


def test_every_json_of_record_is_used():
    """A JSON in docs/data that no block draws from is a result nobody reads (or a typo)."""
    used = {_docs.formatter(b)[1] for page in PAGES for b in _docs.find_blocks(page.read_text(), page.name)}
    kept = {p.stem for p in _docs.DATA.glob("*.json")}
    assert kept <= used, f"docs/data JSON no page shows: {sorted(kept - used)}"


def test_missing_json_fails(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("intro\n" + _block("formats_roundtrip.meshes", "old\n"))
    with pytest.raises(ValueError, match=r"p\.md: block 'formats_roundtrip\.meshes'.*formats_roundtrip\.json is missing"):
        _docs.regenerate([page], data_dir=tmp_path / "empty")


def test_command_must_match_the_json(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(_block("formats_roundtrip.meshes", "old\n", command="python experiments/formats_roundtrip.py --quick --record"))
    with pytest.raises(ValueError, match=r"names the command .*--quick --record.* was written by `python experiments/formats_roundtrip.py --record`"):
        _docs.regenerate([page])


def test_unknown_formatter_fails(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(_block("formats_roundtrip.nonesuch", ""))
    with pytest.raises(ValueError, match=r"p\.md: block 'formats_roundtrip\.nonesuch'.*no formatter 'nonesuch'"):
        _docs.regenerate([page])


def test_rewriting_one_block_keeps_the_rest_byte_identical(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(_docs.DATA / "formats_roundtrip.json", data)
    fresh = _docs.render(_docs.Block("p.md", "formats_roundtrip.headers", CMD, 0, 0), data)
    head, mid, tail = "# Page\r\n\nintro  \n", "\nmiddle ü\n\n", "tail without newline"
    before = head + _block("formats_roundtrip.restore", "stale\nlines\n") + mid + _block("formats_roundtrip.headers", fresh) + tail
    page = tmp_path / "p.md"
    page.write_bytes(before.encode())
    assert _docs.regenerate([page], check=True, data_dir=data) == ["p.md: formats_roundtrip.restore"]
    assert _docs.regenerate([page], data_dir=data) == [str(page)]
    after = page.read_bytes().decode()
    restore = _docs.render(_docs.Block("p.md", "formats_roundtrip.restore", CMD, 0, 0), data)
    assert after == before.replace("stale\nlines\n", restore)
    assert _docs.regenerate([page], data_dir=data) == []  # up to date: not rewritten
    # the JSON changes: only the blocks drawn from it change
    d = json.loads((data / "formats_roundtrip.json").read_text())
    d["synthetic"]["restore_max_difference"]["position"] = 0.5
    (data / "formats_roundtrip.json").write_text(json.dumps(d))
    _docs.regenerate([page], data_dir=data)
    after = page.read_bytes().decode()
    assert "positions within\n0.50 mm" in after
    assert after.startswith(head) and after.endswith(mid + _block("formats_roundtrip.headers", fresh) + tail)


def test_docs_command_check_exit_status(tmp_path, capsys):
    import docs

    page = tmp_path / "p.md"
    page.write_text(_block("formats_roundtrip.restore", "stale\n"))
    assert docs.main([str(page), "--check"]) == 1
    assert "stale: p.md: formats_roundtrip.restore" in capsys.readouterr().out
    assert docs.main([str(page)]) == 0
    assert docs.main([str(page), "--check"]) == 0
    page.write_text(_block("formats_roundtrip.restore", "").replace("<!-- tubejax:end formats_roundtrip.restore -->\n", ""))
    assert docs.main([str(page)]) == 2
    assert "error: p.md: block 'formats_roundtrip.restore' is never closed" in capsys.readouterr().err


@pytest.mark.parametrize(
    "text, message",
    [
        (_block("a.b", "x\n").replace("<!-- tubejax:end a.b -->\n", ""), r"p\.md: block 'a\.b' is never closed"),
        (_block("a.b", "x\n").replace("end a.b", "end a.c"), r"p\.md:3: block 'a\.b' ends with the end marker of 'a\.c'"),
        ("text\n<!-- tubejax:end a.b -->\n", r"p\.md:2: end of block 'a\.b' that never began"),
        (_block("a.b", _block("a.c", "")), r"p\.md:2: block 'a\.c' begins inside block 'a\.b'"),
        (_block("a.b", "") + _block("a.b", ""), r"p\.md:3: block 'a\.b' appears twice"),
        ("<!-- tubejax:begin a.b -->\n<!-- tubejax:end a.b -->\n", r"p\.md:1: malformed begin marker"),
        ("<!-- tubejax:begin ab (cmd) -->\n<!-- tubejax:end ab -->\n", r"p\.md:1: malformed begin marker"),
        ("<!-- tubejax:begin a.b (cmd) -->\nx <!-- tubejax:end a.b -->\n", r"p\.md: block 'a\.b' is never closed"),  # a marker starts its line
        ("<!-- tubejax:start a.b (cmd) -->\n", r"p\.md:1: unknown marker"),
    ],
)
def test_malformed_markers_name_page_and_block(text, message):
    with pytest.raises(ValueError, match=message):
        _docs.find_blocks(text, "p.md")


def test_find_blocks_spans():
    text = "a\n" + _block("x.y", "one\ntwo\n", command="python e.py --q (x)") + "b\n"
    (b,) = _docs.find_blocks(text, "p.md")
    assert (b.name, b.script, b.key, b.command) == ("x.y", "x", "y", "python e.py --q (x)")
    assert text[b.start : b.stop] == "one\ntwo\n"


def test_table_and_numbers():
    assert _docs.table(["a", "b"], [[1, "x"]]) == "| a | b |\n|---|---|\n| 1 | x |"
    assert [_docs.num(x) for x in (0.037, 7.0, 1234.5, 2.2e-5, 1.6e5, 0.0)] == ["0.037", "7.0", "1234", "2.2e-5", "1.6e5", "0"]
    assert _docs.count(1309) == "1,309"
