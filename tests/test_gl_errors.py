"""GLSL backend plumbing: compile errors name file and line, a missing context names the
missing libraries, the GLSL files stay the JAX code's twins, the wheel ships the shaders."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.gl

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ctx():
    from tubejax import gl

    try:
        return gl.default_context()
    except RuntimeError as exc:
        pytest.skip(f"no OpenGL 4.3 context: {exc}")


def test_compile_error_names_file_and_line(ctx, tmp_path):
    from tubejax.gl import ShaderCompileError, compile_program
    from tubejax.gl._shaders import shader_dirs

    (tmp_path / "inc.glsl").write_text("float ok() { return 1.0; }\n\nfloat bad() { return undefined_name; }\n")
    (tmp_path / "a.comp").write_text('// header\n#include "inc.glsl"\nlayout(local_size_x = 1) in;\nvoid main() { float y = ok() + bad(); }\n')
    (tmp_path / "b.frag").write_text('#include "intersect.glsl"\nlayout(location = 0) out vec4 c;\n\nvoid main() { c = vec4(1.0) }\n')
    search = [tmp_path] + shader_dirs()
    with pytest.raises(ShaderCompileError) as err:
        compile_program(ctx, search=search, compute_shader="a.comp")
    assert "inc.glsl:3" in str(err.value) and "undefined_name" in str(err.value)
    assert ("inc.glsl", 3) in err.value.locations
    with pytest.raises(ShaderCompileError) as err:
        compile_program(ctx, search=search, vertex_shader="tubes.vert", fragment_shader="b.frag")
    assert "b.frag:4" in str(err.value)
    (tmp_path / "c.frag").write_text('\n\n#include "nowhere.glsl"\n')
    with pytest.raises(ShaderCompileError, match=r"nowhere\.glsl.*c\.frag:3"):
        compile_program(ctx, search=search, vertex_shader="tubes.vert", fragment_shader="c.frag")


def test_sources_start_with_version_and_constants():
    from tubejax.constants import glsl_defines
    from tubejax.gl import load_source

    src = load_source("tubes.frag")
    assert src.text.startswith("#version 430 core\n")
    assert glsl_defines() in src.text
    # Every file once, even when included several times (poly.glsl by roots.glsl, quartic.glsl
    # and obb.glsl); the box stage includes the library layer, not the kernel.
    assert src.text.count("void bezier_to_monomial(") == 1 and src.text.count("Hit intersect(") == 2  # + sphere tracing's
    text = load_source("tubes.geom").text
    assert text.count("void bezier_to_monomial(") == 1 and text.count("float bisect(") == 1
    assert "Hit intersect(" not in text
    assert load_source("trace.comp", defines={"METHOD": 1}).text.count("#define METHOD 1") == 1


def test_no_context_names_the_missing_libraries(monkeypatch):
    import moderngl

    from tubejax.gl import create_context

    def fail(**kwargs):
        raise Exception("eglGetDisplay failed")  # what glcontext raises without EGL

    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    with pytest.raises(RuntimeError) as err:
        create_context()
    msg = str(err.value)
    assert "libEGL" in msg and "Mesa" in msg and "eglGetDisplay failed" in msg


def test_cli_without_context_is_one_line(monkeypatch, capsys):
    import moderngl

    from tubejax.cli import main
    from tubejax.gl import _context

    def fail(**kwargs):
        raise Exception("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    _context.default_context.cache_clear()
    try:
        assert main(["render", "--size", "8", "8"]) == 1
    finally:
        _context.default_context.cache_clear()  # later tests make a real context again
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "libEGL" in err


def _functions(path: Path):
    """Top-level function names of a Python module, in order."""
    return [n.name for n in ast.parse(path.read_text()).body if isinstance(n, ast.FunctionDef)]


def _glsl_functions(path: Path):
    code = re.sub(r"//[^\n]*", "", path.read_text())
    return re.findall(r"^[A-Za-z_][\w\[\]]*\s+([A-Za-z_]\w*)\s*\([^;{]*\)\s*\{", code, flags=re.M)


#: Every JAX module of the intersection with its GLSL twin. `rename` maps a JAX function to its
#: GLSL name, None where it has no GLSL counterpart: a method's `intersect` is intersect.glsl's
#: (one body, `#define METHOD`), `_pick` is JAX's gather-free indexing, the adaptive method
#: wrappers and `group_by_count` run on the host, `hermite_to_bezier` / `segment_pieces` are
#: the geometry stage's.
TWINS = [
    ("tubejax/_poly.py", "glsl/poly.glsl", {}),
    ("tubejax/_roots.py", "glsl/roots.glsl", {}),
    ("tubejax/_frame.py", "glsl/frame.glsl", {}),
    ("tubejax/_intersect.py", "glsl/intersect.glsl", {"_pick": None}),
    ("tubejax/_split.py", "glsl/split.glsl", {}),
    ("tubejax/_obb.py", "glsl/obb.glsl", {}),
    ("tubejax/methods/bisection.py", "glsl/roots.glsl", {}),
    ("tubejax/methods/newton.py", "glsl/newton.glsl", {"intersect": None}),
    ("tubejax/methods/itp.py", "glsl/itp.glsl", {"intersect": None}),
    ("tubejax/methods/quartic.py", "glsl/quartic.glsl", {"intersect": None}),
    ("tubejax/methods/cubic.py", "glsl/intersect.glsl", {"hermite_to_bezier": None, "segment_pieces": None}),
    ("tubejax/methods/sphere_tracing.py", "glsl/sphere_tracing.glsl", {}),
    ("tubejax/methods/_adaptive.py", "glsl/adaptive.glsl", {"min_iterations_for": None, "adaptive": None, "group_by_count": None}),
]


def test_every_method_has_its_twins():
    """Every method module (and every GLSL method file) appears in TWINS. Not kernel twins:
    `shade.glsl` (render.shade), `bvh.glsl` (the traversal, checked by its results in
    test_gl_bvh.py), `lod.glsl` (the renderer's round-cone level of detail, GLSL only)."""
    from tubejax.methods import METHODS

    listed = {py for py, _, _ in TWINS}
    assert {f"tubejax/methods/{name}.py" for name in METHODS} <= listed
    glsl = {g for _, g, _ in TWINS} | {"glsl/adaptive.glsl", "glsl/shade.glsl", "glsl/bvh.glsl", "glsl/lod.glsl"}
    assert {f"glsl/{p.name}" for p in (ROOT / "glsl").glob("*.glsl")} <= glsl


@pytest.mark.parametrize("py, glsl, rename", TWINS)
def test_glsl_functions_are_the_jax_functions_in_order(py, glsl, rename):
    jax_names = [rename.get(n, n) for n in _functions(ROOT / py) if rename.get(n, n) is not None]
    gl_names = _glsl_functions(ROOT / glsl)
    missing = [n for n in jax_names if n not in gl_names]
    assert not missing, f"{glsl} lacks {missing}"
    first = [gl_names.index(n) for n in jax_names]
    assert first == sorted(first), f"{glsl}: functions out of the order of {py}: {jax_names}"
    assert "shade" in _glsl_functions(ROOT / "glsl/shade.glsl")


def test_glsl_never_spells_the_constants():
    from tubejax import _constants

    values = {k: v for k, v in vars(_constants).items() if k.isupper() and isinstance(v, float) and v not in (0.0, 1.0) and k not in _constants.HOST_ONLY}
    values.update({f"BACKGROUND{i}": v for i, v in enumerate(_constants.BACKGROUND) if v not in (0.0, 1.0)})
    for path in sorted((ROOT / "glsl").iterdir()):
        if path.suffix not in (".glsl", ".vert", ".geom", ".frag", ".comp"):
            continue
        code = re.sub(r"//[^\n]*", "", path.read_text())
        numbers = [float(m) for m in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?|\d+e[-+]?\d+)", code)]
        for name, v in values.items():
            assert not any(abs(x - v) <= 1e-9 * abs(v) for x in numbers), f"{path.name} spells {name} = {v}; use the #define"


def test_wheel_ships_the_shaders(tmp_path):
    """A non-editable install finds its shaders as the package data `tubejax.glsl`."""
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    if build.returncode != 0 and "bdist_wheel" in build.stderr + build.stdout:
        pytest.skip("setuptools here cannot build wheels (no `wheel` package)")
    assert build.returncode == 0, build.stderr
    whl = next(tmp_path.glob("tubejax-*.whl"))
    names = zipfile.ZipFile(whl).namelist()
    shipped = {Path(n).name for n in names if n.startswith("tubejax/glsl/")}
    wanted = {p.name for p in (ROOT / "glsl").iterdir() if p.suffix in (".glsl", ".vert", ".geom", ".frag", ".comp")}
    assert wanted <= shipped
    assert "tubejax/gl/_shaders.py" in names
    target = tmp_path / "site"
    zipfile.ZipFile(whl).extractall(target)
    code = "from tubejax.gl._shaders import shader_dirs, load_source; d = shader_dirs()[0]; print(d); print(len(load_source('tubes.frag').text))"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr
    where, size = run.stdout.split()
    assert str(target) in where and int(size) > 10_000
