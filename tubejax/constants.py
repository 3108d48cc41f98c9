"""The library's numerical constants, public (read them, don't rebind them).

The names of `tubejax._constants`, the single source of JAX's constants and of the GLSL
`#define`s (`glsl_defines`): iteration counts, floors, tolerances, the split constant,
shading and BVH sizes. Kept as a separate module so that code outside the library imports
them without reaching into a private one.
"""

from __future__ import annotations

from . import _constants

__all__ = sorted(name for name in vars(_constants) if name.isupper()) + ["glsl_defines"]
globals().update({name: getattr(_constants, name) for name in __all__})
