"""Host-side packing of tubes and rays into GPU buffers (float32, std430 / vertex layouts)."""

from __future__ import annotations

import dataclasses

import numpy as np

from .._model import Tubes, validate
from .._post import finish
from .._style import Style
from ..render import Image


def pack_nodes(tubes: Tubes) -> np.ndarray:
    """Node buffer `(N, 16)` float32: position, radius | tangent, radius tangent | colour, 0 |
    colour tangent, 0 (zeros without a colour spline). Validates the tubes first."""
    validate(tubes)
    n = tubes.num_nodes
    out = np.zeros((n, 16), np.float32)
    out[:, 0:3] = np.asarray(tubes.position)
    out[:, 3] = np.asarray(tubes.radius)
    out[:, 4:7] = np.asarray(tubes.tangent)
    out[:, 7] = np.asarray(tubes.radius_tangent)
    if tubes.color is not None:
        out[:, 8:11] = np.asarray(tubes.color)
        out[:, 12:15] = np.asarray(tubes.color_tangent)
    return out


def pack_segments(tubes: Tubes) -> np.ndarray:
    """Segment index buffer `(M, 2)` int32 (the line list)."""
    return np.ascontiguousarray(np.asarray(tubes.segments), dtype=np.int32)


def read_array(buffer, dtype, shape) -> np.ndarray:
    """A buffer's contents as a numpy array of the given shape (a copy)."""
    return np.frombuffer(buffer.read(), dtype=dtype).reshape(shape).copy()


def read_image(color_texture, data_texture, width: int, height: int, style=None, pixel_angle: float | None = None):
    """A `tubejax.render.Image` from the two float targets both GL renderers write: colour
    (alpha 1 on hits, 0 elsewhere), and (distance, t, segment id + 1, 1) with alpha 0 where
    nothing was hit; rows flipped once (GL's row 0 is the bottom). The targets hold the
    sample image of `style` (a `tubejax.Style`, default the exact render), finished on the
    host (`tubejax._post.finish`); `pixel_angle` (`Camera.pixel_angle`) is what darkening
    and outlines need: without it those two are left out."""
    style = Style() if style is None else style
    if pixel_angle is None:
        style = dataclasses.replace(style, darkening=0.0, outline=0.0)
    col = np.frombuffer(color_texture.read(), np.float32).reshape(height, width, 4)[::-1]
    data = np.frombuffer(data_texture.read(), np.float32).reshape(height, width, 4)[::-1]
    hit = data[..., 3] > 0.5
    segment = np.where(hit, np.rint(data[..., 2]) - 1, -1).astype(np.int32)
    # Premultiplied: a miss holds colour 0 whatever the shader left there.
    alpha = np.where(hit, col[..., 3], 0.0)
    color = col[..., :3] * alpha[..., None]
    color, alpha, depth, t, segment = finish(color, alpha, np.where(hit, data[..., 0], np.inf), data[..., 1], segment, style, 1.0 if pixel_angle is None else pixel_angle)
    return Image(color=color, depth=depth, t=t, segment=segment, alpha=alpha)
