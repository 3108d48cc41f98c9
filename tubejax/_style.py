"""`Style`: how a rendered image looks (anti-aliasing, depth darkening, outlines, background,
alpha, minimum footprint); the same options for every renderer.

Every backend draws the same *sample image* (k x k samples per pixel, `samples`), and the
host finishes it the same way (`tubejax._post.finish`), so the options mean the same thing
and give the same pixels up to the kernels' own differences. `Style()` is the exact render
(the validation tests' and the API's default); `DISPLAY` is what the command line draws.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np

from ._constants import BACKGROUND, MSAA4_OFFSETS

#: Anti-aliasing modes: none, 4x MSAA (GL: a multisample framebuffer shaded per sample; JAX:
#: the same four sample rays), 2x2 or 4x4 supersampling (drawn at k x the size).
AA_MODES = ("none", "msaa4", "ssaa2", "ssaa4")


def _colour(name: str, value) -> tuple:
    c = np.asarray(value, np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)) or c.min() < 0 or c.max() > 1:
        raise ValueError(f"{name} must be 3 numbers in [0, 1] (RGB), got {np.asarray(value).tolist()}")
    return tuple(float(x) for x in c)


class Style(eqx.Module):
    """Image options.

    - `aa`: one of `AA_MODES`. With anti-aliasing, `Image.color` and `Image.alpha` average the
      pixel's samples, and `depth`, `t`, `segment` are those of its nearest hit sample.
    - `darkening` (0: off, up to 1): depth darkening, the strength by which a sample lying
      behind the hits around it is darkened, over a Gaussian of `darkening_radius` pixels.
    - `outline` (pixels, 0: off): silhouette lines of that width, in `outline_color`, just
      behind every depth discontinuity (on the background and on the tubes behind; see
      `_constants.OUTLINE_GAP`); they count as covered in `alpha`.
    - `background`: RGB in [0, 1] behind the tubes; `transparent`: no background, the image
      is straight (unassociated) colour with alpha = coverage (`Image.rgba`).
    - `footprint` (pixels, 0: off): a display option; every tube is drawn at least this wide
      (node radii raised to footprint / 2 pixel sizes at their depth, `tubejax.min_footprint`),
      so tubes thinner than a pixel stay continuous. Not an exact render.
    """

    aa: str = eqx.field(default="none", static=True)
    darkening: float = eqx.field(default=0.0, static=True)
    darkening_radius: float = eqx.field(default=4.0, static=True)
    outline: float = eqx.field(default=0.0, static=True)
    outline_color: tuple = eqx.field(default=(0.0, 0.0, 0.0), static=True)
    background: tuple = eqx.field(default=BACKGROUND, static=True)
    transparent: bool = eqx.field(default=False, static=True)
    footprint: float = eqx.field(default=0.0, static=True)

    def __check_init__(self):
        if self.aa not in AA_MODES:
            raise ValueError(f"aa must be one of {', '.join(AA_MODES)}, got {self.aa!r}")
        for name, lo, hi in (("darkening", 0.0, 1.0), ("outline", 0.0, 64.0), ("footprint", 0.0, 1e4)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and lo <= v <= hi):
                raise ValueError(f"{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        r = self.darkening_radius
        if not (isinstance(r, (int, float, np.floating, np.integer)) and 0 < r <= 256):
            raise ValueError(f"darkening_radius must be a number of pixels in (0, 256], got {r!r}")
        _colour("background", self.background)
        _colour("outline_color", self.outline_color)

    @property
    def factor(self) -> int:
        """k: the sample image has k x k samples per pixel."""
        return {"none": 1, "msaa4": 2, "ssaa2": 2, "ssaa4": 4}[self.aa]

    @property
    def samples(self) -> np.ndarray:
        """Sample positions `(k*k, 2)` within a pixel, (x, y) from its top-left corner, in the
        order of the cells of the pixel's k x k block in the sample image (row-major)."""
        if self.aa == "msaa4":
            return np.asarray(MSAA4_OFFSETS, np.float64)
        k = self.factor
        g = (np.arange(k) + 0.5) / k
        return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)

    @property
    def post(self) -> bool:
        """Whether the host has more to do than copy the buffers (any option set)."""
        return self != Style(background=self.background)


#: The command line's defaults (`tubejax render`, `tubejax view`): 2x2 supersampling, mild
#: depth darkening, every tube at least one pixel wide. (On llvmpipe 2x2 supersampling costs
#: 3.5 to 3.7x the CPU time of a frame without, 4x MSAA 4.2 to 6.9x, for the same four rays
#: per pixel: experiments/image_gallery.py, docs/images.md.)
DISPLAY = Style(aa="ssaa2", darkening=0.5, footprint=1.0)
