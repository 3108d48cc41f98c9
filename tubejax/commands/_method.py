"""`--method` and `--iterations`, shared by `render`, `view` and `trace`."""

from __future__ import annotations

from ._args import ITERATIONS, UsageError


def add_method_options(parser) -> None:
    """Add `--method` (every name in `tubejax.methods.METHODS`) and `--iterations`."""
    from .._constants import DEFAULT_METHOD
    from ..methods import METHODS

    parser.add_argument("--method", choices=tuple(METHODS), default=DEFAULT_METHOD, help="intersection method (tubejax.methods); every one has a GLSL twin")
    parser.add_argument("--iterations", type=ITERATIONS, default=None,
                        help=f"root-finder iterations, 1 to 1000 (default: the method's: {', '.join(f'{n} {m.default_iterations}' for n, m in METHODS.items())})")


def method_and_iterations(args, *, glsl: bool, adaptive_limit: int | None = None):
    """The method name and iteration count the options give; `UsageError` for a method the
    GLSL backend lacks. `adaptive_limit`: the count where an adaptive run gives none."""
    from ..methods import get_method, glsl_method_defines

    if glsl:
        try:
            glsl_method_defines(args.method)
        except ValueError as exc:
            raise UsageError(f"argument --method: {exc}") from None
    if args.iterations is not None:
        return args.method, args.iterations
    return args.method, adaptive_limit or get_method(args.method).default_iterations
