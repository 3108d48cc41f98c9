"""What every sub-command shares: validating argument types, declared input and output
paths, the help layout and the two kinds of error.

Every check runs before any work (loading, compiling, rendering):

1. numbers, by `type=` functions made with `number(...)`: finite, in a stated range,
   integral where a count is meant; argparse reports a bad one as
   `argument --fov: must be a number in (0, 180), got 0`;
2. paths, declared with `add_input` / `add_output` (their formats, listed in `--help`) and
   checked together by `check_paths`, which `tubejax.cli.main` calls after parsing:
   inputs exist, are regular readable files with a known extension; outputs have a known
   extension, are not folders, special files or one of the inputs, their folder can be
   written (probed with a temporary file), and an existing output is kept unless `--force`
   (or the output is a documented scratch default, like `render`'s `tubejax_render.png`);
3. what depends on the machine (the largest image a backend can hold: `check_image_size`).

`UsageError` (exit status 2) is a wrong command line; any other `ValueError` (status 1)
is bad data in a file. `tubejax.cli.main` prints either as one line.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path


class UsageError(ValueError):
    """A wrong command line (exit status 2), as opposed to bad data in a file (status 1)."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Module docstrings as written, and `(default: X)` after every option that has one."""

    def _get_help_string(self, action):
        if action.default in (None, False, argparse.SUPPRESS) or "(default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """An `ArgumentParser` whose errors are one line (no usage block) and whose
    sub-parsers share the help layout and the declared paths."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        self.set_defaults(_paths=[], _prog=self.prog)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# ---------------------------------------------------------------- numbers


def _fmt(x) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


def _interval(lo, hi, open_lo, open_hi) -> str:
    if lo is not None and hi is not None:
        return f"{'(' if open_lo else '['}{_fmt(lo)}, {_fmt(hi)}{')' if open_hi else ']'}"
    if lo is not None:
        return f"{'>' if open_lo else '>='} {_fmt(lo)}"
    if hi is not None:
        return f"{'<' if open_hi else '<='} {_fmt(hi)}"
    return ""


def number(lo=None, hi=None, *, open_lo=False, open_hi=False, integer=False):
    """An argparse `type=` function: a finite number (an integer if `integer`; `1e6` is
    accepted for one) within [lo, hi] (open ends where asked); the error names the range."""
    kind = "an integer" if integer else "a number"
    rng = _interval(lo, hi, open_lo, open_hi)
    want = f"{kind} {'in ' if lo is not None and hi is not None else ''}{rng}".strip()

    def parse(text: str):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}") from None
        if not math.isfinite(value) or (integer and not value.is_integer()):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        if lo is not None and (value < lo or (open_lo and value == lo)):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        if hi is not None and (value > hi or (open_hi and value == hi)):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        return int(value) if integer else value

    parse.__name__ = want  # argparse names the type in some messages
    return parse


#: Largest count a numpy index of the kernels' int32 arrays holds.
INT32_MAX = 2**31 - 1
FINITE = number()
POSITIVE = number(0, open_lo=True)
NON_NEGATIVE = number(0)
COUNT = number(1, INT32_MAX, integer=True)
COUNT0 = number(0, INT32_MAX, integer=True)
SEED = number(0, 2**32 - 1, integer=True)
ITERATIONS = number(1, 1000, integer=True)
#: Narrower than 0.01 degrees the far camera sits beyond float32 precision of the scene.
FOV = number(0.01, 180, open_hi=True)
ELEVATION = number(-90, 90)


def comma_list(choices):
    """An argparse `type=` function: a comma-separated list of names out of `choices`."""
    choices = tuple(choices)

    def parse(text: str):
        names = [n.strip() for n in text.split(",") if n.strip()]
        unknown = [n for n in names if n not in choices]
        if unknown or not names:
            raise argparse.ArgumentTypeError(f"unknown name(s) {', '.join(unknown) or repr(text)}; choose from {', '.join(choices)}")
        return tuple(names)

    parse.__name__ = "list"
    return parse


def count_list(text: str):
    """An argparse `type=` function: a comma-separated list of counts >= 1."""
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        values = ()
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"must be comma-separated whole numbers >= 1, got {text!r}")
    return values


count_list.__name__ = "list"


# ---------------------------------------------------------------- paths


@dataclass(frozen=True)
class PathArg:
    """A declared path argument: `role` "input", "output" or "folder" (an output folder)."""

    dest: str
    name: str
    role: str
    formats: tuple | None
    what: str
    default: object = None
    scratch: bool = False  # an existing file at the default path is replaced (documented)


def _declare(parser, role, flags, formats, what, scratch, kwargs) -> argparse.Action:
    formats = tuple(formats) if formats is not None else None
    if formats:
        kwargs["help"] = f"{kwargs.get('help', what)} [{', '.join(formats)}]"
    action = parser.add_argument(*flags, **kwargs)
    name = action.option_strings[0] if action.option_strings else (action.metavar or action.dest.upper())
    parser.get_default("_paths").append(PathArg(action.dest, name, role, formats, what, action.default, scratch))
    return action


def add_input(parser, *flags, formats=None, what="file", **kwargs) -> argparse.Action:
    """`parser.add_argument` for an input file; `formats` (extensions) are listed in the help."""
    return _declare(parser, "input", flags, formats, what, False, kwargs)


def add_output(parser, *flags, formats=None, what="file", scratch=False, **kwargs) -> argparse.Action:
    """`parser.add_argument` for an output file (checked by `check_paths` before any work).
    `scratch`: the default path may be replaced without `--force` (say so in the help)."""
    return _declare(parser, "output", flags, formats, what, scratch, kwargs)


def add_folder(parser, *flags, what="output folder", **kwargs) -> argparse.Action:
    """`parser.add_argument` for an output folder (created if absent; not a file)."""
    return _declare(parser, "folder", flags, None, what, False, kwargs)


def _values(args, spec):
    value = getattr(args, spec.dest, None)
    if value is None:
        return []
    return [Path(v) for v in (value if isinstance(value, (list, tuple)) else [value])]


def _writable_folder(path: Path, name: str) -> None:
    """Probe that files can be created in `path`'s folder (or the nearest existing parent)."""
    folder = path.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise UsageError(f"argument {name}: cannot create {path}: {folder} is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tubejax-probe.", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise UsageError(f"argument {name}: cannot write into folder {folder} ({exc.strerror})") from None


def _check_input(path: Path, spec: PathArg) -> None:
    name = spec.name
    if not path.exists():
        raise UsageError(f"argument {name}: no such {spec.what}: {path}")
    if path.is_dir():
        raise UsageError(f"argument {name}: {path} is a folder, not a {spec.what}")
    if not path.is_file():
        raise UsageError(f"argument {name}: {path} is not a regular file")
    if spec.formats and path.suffix.lower() not in spec.formats:
        raise UsageError(f"argument {name}: unknown extension {path.suffix!r} of {path}; a {spec.what} is one of {', '.join(spec.formats)}")
    try:
        with open(path, "rb"):
            pass
    except OSError as exc:
        raise UsageError(f"argument {name}: cannot read {path} ({exc.strerror})") from None


def _check_output(path: Path, spec: PathArg, force: bool, inputs=()) -> None:
    name = spec.name
    if path.is_dir():
        raise UsageError(f"argument {name}: {path} is a folder; give a file name")
    if spec.formats and path.suffix.lower() not in spec.formats:
        raise UsageError(f"argument {name}: cannot write {path}: the extension must be one of {', '.join(spec.formats)}")
    if path.exists() or path.is_symlink():
        if not path.is_file():
            raise UsageError(f"argument {name}: {path} exists and is not a regular file")
        for q, ispec in inputs:
            if os.path.samefile(path, q) and not force:
                raise UsageError(f"argument {name}: {path} is also the input {ispec.name}; refusing to overwrite it (--force allows it)")
        if not (force or (spec.scratch and str(path) == str(spec.default))):
            raise UsageError(f"argument {name}: {path} exists; pass --force to replace it")
        try:  # opened, not written: a read-only file (EACCES) is replaced by the rename
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))
        except OSError as exc:
            if exc.errno == errno.EPERM:  # immutable or append-only: the rename would fail too
                raise UsageError(f"argument {name}: {path} cannot be replaced ({exc.strerror})") from None
    _writable_folder(path, name)


def _check_folder(path: Path, spec: PathArg) -> None:
    if path.exists() and not path.is_dir():
        raise UsageError(f"argument {spec.name}: {path} exists and is not a folder")
    _writable_folder(path / "probe", spec.name)  # in the folder itself, or where it will be made


def check_paths(args) -> None:
    """Check every declared path of a parsed command line (see the module docstring);
    `UsageError` naming the argument for the first problem. Nothing is created."""
    specs = getattr(args, "_paths", [])
    force = bool(getattr(args, "force", False))
    inputs = []
    for spec in specs:
        if spec.role == "input":
            for p in _values(args, spec):
                _check_input(p, spec)
                inputs.append((p, spec))
    seen = {}
    for spec in specs:
        if spec.role == "input":
            continue
        for p in _values(args, spec):
            if spec.role == "folder":
                _check_folder(p, spec)
                continue
            _check_output(p, spec, force, inputs)
            key = os.path.abspath(p)
            if key in seen:
                raise UsageError(f"arguments {seen[key]} and {spec.name} name the same file {p}")
            seen[key] = spec.name


def check_output_path(path, name: str, *, force: bool = False, formats=None, what="file") -> None:
    """`check_paths`'s test of one output known only after parsing (e.g. a default inside a
    folder argument)."""
    spec = PathArg(name, name, "output", tuple(formats) if formats else None, what)
    _check_output(Path(path), spec, force)


# ---------------------------------------------------------------- common options


def add_common(parser, *, outputs: bool = True, jax: bool = True, progress: bool = True) -> None:
    """The options every sub-command has: `--debug`, and where they apply `--force`
    (replace existing outputs), `--progress` and `--no-cache` (JAX's compilation cache)."""
    g = parser.add_argument_group("common options")
    if outputs:
        g.add_argument("--force", action="store_true", help="replace existing output files (and allow an output that is also an input)")
    if progress:
        g.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress display on stderr (auto: when stderr is a terminal)")
    if jax:
        g.add_argument("--no-cache", action="store_true", help="do not use the persistent JAX compilation cache (~/.cache/tubejax/jax)")
    g.add_argument("--debug", action="store_true", help="show the Python traceback of an error")


def progress_enabled(args) -> bool:
    """`--progress`: on, off, or (auto) on when stderr is a terminal."""
    mode = getattr(args, "progress", "auto")
    return mode == "on" or (mode == "auto" and sys.stderr.isatty())


def use_compilation_cache(args) -> None:
    """JAX's persistent compilation cache unless `--no-cache` (or one is configured already,
    e.g. by JAX_COMPILATION_CACHE_DIR), so a second run does not compile again."""
    if getattr(args, "no_cache", True):
        return
    import jax

    if not jax.config.jax_compilation_cache_dir:
        from ..fit import enable_compilation_cache

        enable_compilation_cache()


# ---------------------------------------------------------------- machine limits

#: Host bytes per pixel a frame needs, by backend: the peak resident memory per pixel
#: measured above a small frame's (a helix covering half the image: GLSL 97 B at 2048^2,
#: jax 669 B at 1024^2, jax-trace 216 B at 512^2), with a margin.
BYTES_PER_PIXEL = {"glsl": 160, "jax": 768, "jax-trace": 384}


def available_memory() -> int:
    """Bytes of memory available to this process (MemAvailable; total memory elsewhere)."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def gl_size_limit() -> tuple[int, str]:
    """The largest image side the GL driver can render (texture, renderbuffer and viewport
    limits), with the name of the binding limit; needs a GL context."""
    from ..gl import default_context

    info = default_context().info
    limits = {
        "GL_MAX_TEXTURE_SIZE": info["GL_MAX_TEXTURE_SIZE"],
        "GL_MAX_RENDERBUFFER_SIZE": info["GL_MAX_RENDERBUFFER_SIZE"],
        "GL_MAX_VIEWPORT_DIMS": min(info["GL_MAX_VIEWPORT_DIMS"]),
    }
    name = min(limits, key=limits.get)
    return int(limits[name]), name


def check_image_size(width: int, height: int, backend: str, name: str = "--size", factor: int = 1, aa: str = "") -> None:
    """`UsageError` when a `width x height` frame cannot be made by `backend`: beyond the GL
    driver's limits (glsl), beyond int32 pixel indices, or needing more memory than is free.
    `factor`: the frame is drawn at `factor` x the size (anti-aliasing `aa`'s sample image)."""
    kw, kh = factor * width, factor * height
    drawn = f" ({kw}x{kh} samples with --aa {aa})" if factor > 1 else ""
    if kw * kh + 1 > INT32_MAX:
        raise UsageError(f"argument {name}: {width}x{height}{drawn} has more than 2^31 pixels")
    if backend == "glsl":
        side, limit = gl_size_limit()
        if max(kw, kh) > side:
            raise UsageError(f"argument {name}: {width}x{height}{drawn} exceeds the GL driver's {limit} of {side} pixels per side")
    need = kw * kh * BYTES_PER_PIXEL[backend]
    have = available_memory()
    if need > have:
        raise UsageError(f"argument {name}: {width}x{height}{drawn} needs about {need / 2**30:.1f} GiB with backend {backend}; {have / 2**30:.1f} GiB are available")
