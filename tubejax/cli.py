"""The `tubejax` command line. Each sub-command lives in `tubejax/commands/<name>.py` and
exposes `register(subparsers)`, which adds its parser and sets `func` (args -> exit code)."""

from __future__ import annotations

import argparse
import importlib
import sys

#: Sub-command modules, in the order `tubejax --help` lists them.
COMMANDS = ["render", "view", "trace", "fit", "study", "bench"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tubejax", description="Ray casting of Hermite spline tubes (JAX reference and GLSL).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"tubejax.commands.{name}").register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        # User errors (bad files, bad values, no GL context) get one line, not a traceback.
        print(f"tubejax {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
