"""Shader sources: `#include` resolution, the constants' `#define`s, readable compile errors.

Sources live in the top-level `glsl/` folder of a checkout, shipped in the wheel as the
package data `tubejax.glsl`. `load_source` splices included files in (each once) and numbers
the lines of file k as k * LINE_BLOCK + line with `#line` directives; `compile_program` turns
the positions in a driver's compile log back into "file:line". (Line numbers rather than the
directive's source-string number, because Mesa reports source 0 for some errors.)
"""

from __future__ import annotations

import importlib.resources
import re
from dataclasses import dataclass, field
from pathlib import Path

from .._constants import glsl_defines
from ._context import GL_REQUIRE

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
#: Lines of the k-th spliced file are numbered from k * LINE_BLOCK + 1.
LINE_BLOCK = 100_000


class ShaderCompileError(RuntimeError):
    """A shader failed to compile or link; the message names the file and line."""

    def __init__(self, message: str, locations=()):
        super().__init__(message)
        #: `(file name, line)` pairs found in the driver's log.
        self.locations = list(locations)


def shader_dirs():
    """Where shader files are looked up: the checkout's `glsl/`, else the installed package data."""
    here = Path(__file__).resolve().parents[2] / "glsl"
    if (here / "intersect.glsl").is_file():
        return [here]
    return [importlib.resources.files("tubejax.glsl")]


@dataclass
class Source:
    """Spliced GLSL text and the file name of each line block (`line // LINE_BLOCK`)."""

    text: str
    files: dict = field(default_factory=dict)  # block number -> file name


def _find(name, search):
    for root in search:
        cand = root.joinpath(name)
        if cand.is_file():
            return cand
    return None


def load_source(name: str, defines: dict | None = None, search=None) -> Source:
    """`#version`, the constants' `#define`s (plus `defines`), then file `name` with its includes."""
    search = list(search) if search is not None else shader_dirs()
    files = {0: "<prologue>", 1: "<tubejax._constants.glsl_defines()>"}
    extra = "".join(f"#define {k} {v}\n" for k, v in (defines or {}).items())
    out = [f"#version {GL_REQUIRE} core\n", f"#line {LINE_BLOCK + 1}\n", glsl_defines(), extra]
    done = set()

    def splice(fname, origin):
        path = _find(fname, search)
        if path is None:
            where = f" (included from {origin[0]}:{origin[1]})" if origin else ""
            raise ShaderCompileError(f"shader file {fname!r} not found in {', '.join(map(str, search))}{where}", [origin] if origin else [])
        if fname in done:  # every file once, as with #pragma once
            return
        done.add(fname)
        num = len(files)
        files[num] = fname
        out.append(f"#line {num * LINE_BLOCK + 1}\n")
        for lineno, line in enumerate(path.read_text().splitlines(), start=1):
            m = _INCLUDE.match(line)
            if m:
                splice(m.group(1), (fname, lineno))
                out.append(f"#line {num * LINE_BLOCK + lineno + 1}\n")
            else:
                out.append(line + "\n")

    splice(name, None)
    return Source("".join(out), files)


# Positions in compile logs: Mesa "N:L(C):", NVIDIA "N(L) :", AMD/others "ERROR: N:L:".
_POS = [
    re.compile(r"(?<![\w.])(\d+):(\d+)\((\d+)\)"),
    re.compile(r"(?<![\w.:])(\d+)\((\d+)\)(?=\s*:)"),
    re.compile(r"(?<=ERROR: )(\d+):(\d+)(?=:)"),
]


def translate_log(log: str, files: dict):
    """Rewrite the positions in a driver log as `file:line[:col]`; also return them."""
    found = []

    def sub(m):
        num, line = divmod(int(m.group(2)), LINE_BLOCK)
        if num not in files:
            return m.group(0)
        found.append((files[num], line))
        col = f":{m.group(3)}" if m.re is _POS[0] else ""
        return f"{files[num]}:{line}{col}"

    for pat in _POS:
        log = pat.sub(sub, log)
    return log, found


def compile_program(ctx, defines: dict | None = None, search=None, **stages):
    """A `moderngl.Program` (or `ComputeShader` with `compute_shader=`) from shader file names.

    `stages`: `vertex_shader=`, `geometry_shader=`, `fragment_shader=` or `compute_shader=`
    file names. Compile errors raise `ShaderCompileError` naming the file and line.
    """
    import moderngl

    sources = {stage: load_source(fname, defines, search) for stage, fname in stages.items() if fname}
    try:
        if "compute_shader" in sources:
            return ctx.compute_shader(sources["compute_shader"].text)
        return ctx.program(**{k: v.text for k, v in sources.items()})
    except moderngl.Error as exc:
        msg = str(exc)
        # moderngl names the failing stage in its message; translate with that stage's files.
        stage = next((s for s in sources if s in msg), None)
        files = sources[stage].files if stage else {}
        text, found = translate_log(msg, files)
        names = ", ".join(f"{s.replace('_shader', '')} {sources[s].files[2]}" for s in sources)
        raise ShaderCompileError(f"GLSL build failed ({names}):\n{text.strip()}", found) from exc
