"""The `tubejax` command line. Each sub-command lives in `tubejax/commands/<name>.py` and
exposes `register(subparsers)`, which adds its parser and sets `func` (args -> exit code)
and, where the options need more than their `type=` checks, `check` (args -> None, raising
`UsageError`), which runs before the paths are checked and before `func`.

Conventions (`tubejax/commands/_args.py`): the input is positional, formats are listed in
`--help` with every default, outputs take their format from the extension, every argument
and path is checked before any work, and existing outputs are kept unless `--force`.
Errors are one line on stderr: exit status 2 for a wrong command line, 1 for bad data or
a failure (`--debug` shows the traceback), 130 after Ctrl-C (saying what was kept).
"""

from __future__ import annotations

import importlib
import sys
import warnings

from .commands._args import Parser, UsageError, check_paths

#: Sub-command modules, in the order `tubejax --help` lists them.
COMMANDS = ["render", "view", "trace", "fit", "export", "study", "bench"]


def build_parser() -> Parser:
    from . import __version__

    parser = Parser(prog="tubejax", description="Ray casting of Hermite spline tubes (JAX reference and GLSL).")
    parser.add_argument("--version", action="version", version=f"tubejax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        importlib.import_module(f"tubejax.commands.{name}").register(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.strerror}: {exc.filename}" if exc.filename else exc.strerror
    text = " ".join(str(exc).split())  # JAX and driver messages can span lines
    return text or type(exc).__name__


def main(argv=None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors (already printed)
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    prog = args._prog
    debug = getattr(args, "debug", False)
    shown = warnings.showwarning
    warnings.showwarning = lambda message, category, *a, **k: print(f"{prog}: warning: {message}", file=sys.stderr)
    try:
        if getattr(args, "check", None):
            args.check(args)  # the command's own argument checks, then the paths: before any work
        check_paths(args)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if debug:
            raise
        saved = getattr(args, "on_interrupt", None)
        print(f"{prog}: interrupted; {saved() if saved else 'nothing was written (outputs are written only when a run completes)'}", file=sys.stderr)
        return 130
    except Exception as exc:
        if debug:
            raise
        if isinstance(exc, UsageError):
            print(f"{prog}: error: {_one_line(exc)} (see {prog} --help)", file=sys.stderr)
            return 2
        if isinstance(exc, (ValueError, OSError, RuntimeError, MemoryError)):
            # Bad data, unwritable files, no GL context, out of memory: one line, no traceback.
            print(f"{prog}: error: {_one_line(exc) if not isinstance(exc, MemoryError) else 'out of memory'}", file=sys.stderr)
            return 1
        print(f"{prog}: internal error: {type(exc).__name__}: {_one_line(exc)} (rerun with --debug for the traceback)", file=sys.stderr)
        return 1
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    raise SystemExit(main())
