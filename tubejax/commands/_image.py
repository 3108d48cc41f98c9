"""Camera, image and colour options, shared by `render` and `view` (`tubejax.Style`,
`tubejax.camera`, `tubejax._colors`).

- camera: `--view far|close`, `--angle`, `--elevation` (an orbit about +z), or
  `--standard-view NAME`, or `--eye X Y Z [--target X Y Z] [--up X Y Z]`; `--fov`.
- image: `--aa`, `--darkening`, `--darkening-radius`, `--outline`, `--outline-color`,
  `--background`, `--transparent`, `--footprint` (defaults: `tubejax._style.DISPLAY`).
- colour: `--color-by file|direction|radius|x|y|z|values|NAME` (`--values FILE`: one
  number per node; NAME: a per-node scalar the tube file carries, `Tubes.value_names`),
  `--cmap`, `--vmin`, `--vmax`, `--colorbar`.

Conflicting or incomplete combinations are refused by `check_options` before any work.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._args import ELEVATION, FINITE, FOV, UsageError, add_input, number

#: Orbit defaults (documented in the help; None marks "not given" for the conflict checks).
ANGLE, ELEVATION_DEFAULT = 30.0, 20.0
#: The built-in colourings; any other --color-by names a scalar of the tube file (these win
#: over a file scalar of the same name).
COLOR_BY = ("file", "direction", "radius", "x", "y", "z", "values")
VALUE_FORMATS = (".npy", ".txt", ".csv")


def color(text: str) -> tuple:
    """An argparse `type=`: a matplotlib colour (name, #rrggbb, a grey level '0.3') or R,G,B in [0, 1]."""
    from matplotlib.colors import to_rgb

    parts = text.split(",")
    try:
        if len(parts) == 3:
            rgb = tuple(float(p) for p in parts)
            if not all(0 <= c <= 1 for c in rgb):
                raise ValueError
            return rgb
        return tuple(float(c) for c in to_rgb(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a colour (a name like white, #rrggbb, a grey level like 0.3, or R,G,B in [0, 1]), got {text!r}") from None


def cmap_name(text: str) -> str:
    """An argparse `type=`: the name of a matplotlib colour map."""
    from .._colors import colormap

    try:
        colormap(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def scalar_name(text: str) -> str:
    """An argparse `type=`: a built-in colouring or a scalar name (checked against the tube
    file once it is read, `color_tubes`)."""
    from .._model import check_value_names

    if text in COLOR_BY:
        return text
    try:
        check_value_names((text,))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"must be one of {', '.join(COLOR_BY)} or a scalar name: {exc}") from None
    return text


def add_camera_options(p, *, orbit_help="orbit") -> None:
    from ..camera import STANDARD_VIEWS

    g = p.add_argument_group("camera (an orbit about +z, a standard view, or an explicit eye)")
    g.add_argument("--view", choices=("far", "close"), default=None, help="distance: far (the set's bounding sphere fits both axes of the view) or close (1/3 of it) (default: far)")
    g.add_argument("--angle", type=FINITE, default=None, help=f"{orbit_help} angle about +z in degrees, from +x (default: {ANGLE:g})")
    g.add_argument("--elevation", type=ELEVATION, default=None, help=f"{orbit_help} elevation in degrees, in [-90, 90] (default: {ELEVATION_DEFAULT:g})")
    g.add_argument("--standard-view", choices=tuple(STANDARD_VIEWS), default=None,
                   help="look from a side, world axes read as RAS+ (right: from +x, front: from +y, top: from +z); axial, coronal, sagittal: radiological (patient's right on the image's left; axial from the feet)")
    g.add_argument("--eye", type=FINITE, nargs=3, default=None, metavar=("X", "Y", "Z"), help="camera position (world units)")
    g.add_argument("--target", type=FINITE, nargs=3, default=None, metavar=("X", "Y", "Z"), help="point looked at, with --eye (default: the centre of the set)")
    g.add_argument("--up", type=FINITE, nargs=3, default=None, metavar=("X", "Y", "Z"), help="up direction, with --eye (default: 0 0 1)")
    g.add_argument("--fov", type=FOV, default=45.0, help="vertical field of view in degrees, in [0.01, 180)")


def add_style_options(p) -> None:
    from .._style import AA_MODES, DISPLAY

    g = p.add_argument_group("image (tubejax.Style)")
    g.add_argument("--aa", choices=AA_MODES, default=DISPLAY.aa, help="anti-aliasing: 4x multisampling (one ray per sample) or 2x2 / 4x4 supersampling")
    g.add_argument("--darkening", type=number(0, 1), default=DISPLAY.darkening, help="depth darkening strength in [0, 1] (0: off): tubes behind others are darkened")
    g.add_argument("--darkening-radius", type=number(0, 256, open_lo=True), default=DISPLAY.darkening_radius, metavar="PX", help="reach of the depth darkening in pixels, in (0, 256]")
    g.add_argument("--outline", type=number(0, 64), default=DISPLAY.outline, metavar="PX", help="silhouette line width in pixels, in [0, 64] (0: off)")
    g.add_argument("--outline-color", type=color, default=DISPLAY.outline_color, metavar="COLOUR", help="outline colour (default: black)")
    g.add_argument("--background", type=color, default=DISPLAY.background, metavar="COLOUR", help="background colour: a name, #rrggbb, a grey level or R,G,B (default: white)")
    g.add_argument("--transparent", action="store_true", help="transparent background: the image's alpha is the coverage (PNG, TIFF)")
    g.add_argument("--footprint", type=number(0, 1e4), default=DISPLAY.footprint, metavar="PX",
                   help="draw every tube at least this many pixels wide (radii raised where thinner; a display option, 0 for exact renders)")
    c = p.add_argument_group("colour")
    c.add_argument("--color-by", type=scalar_name, default="file", metavar="|".join(COLOR_BY) + "|NAME",
                   help="file: the file's colours (grey without); direction: |tangent| as RGB (x red, y green, z blue); radius, x, y, z: that per-node scalar; values: the numbers in --values; NAME: the file's per-node scalar of that name (e.g. a .trk scalar); scalars go through --cmap")
    add_input(c, "--values", metavar="FILE", formats=VALUE_FORMATS, what="values file", help="one number per node, for --color-by values")
    c.add_argument("--cmap", type=cmap_name, default=None, help="matplotlib colour map of a scalar colouring (default: viridis)")
    c.add_argument("--vmin", type=FINITE, default=None, help="scalar mapped to the colour map's low end (default: the smallest value)")
    c.add_argument("--vmax", type=FINITE, default=None, help="scalar mapped to the colour map's high end (default: the largest value)")
    c.add_argument("--colorbar", action="store_true", help="add a colour bar to the right of the image (scalar colourings)")


def check_options(args, *, out=None) -> None:
    """`UsageError` for conflicting or incomplete camera, image and colour options; `out`:
    the output image path (a transparent image needs a format with alpha)."""
    if args.eye is not None:
        for name in ("view", "angle", "elevation", "standard_view"):
            if getattr(args, name) is not None:
                raise UsageError(f"argument --{name.replace('_', '-')}: not allowed with --eye (the eye is given)")
    else:
        for name in ("target", "up"):
            if getattr(args, name) is not None:
                raise UsageError(f"argument --{name}: needs --eye")
    if args.standard_view is not None:
        for name in ("angle", "elevation"):
            if getattr(args, name) is not None:
                raise UsageError(f"argument --{name}: not allowed with --standard-view")
    if args.eye is not None:
        from ..camera import check_look_at

        _camera_or_usage(lambda: check_look_at(args.eye, args.target, args.up or (0.0, 0.0, 1.0)))
    scalar = args.color_by not in ("file", "direction")
    if (args.color_by == "values") != (args.values is not None):
        raise UsageError("argument --values: needed by --color-by values, and only with it" if args.values is None else "argument --values: only with --color-by values")
    if not scalar:
        for name in ("cmap", "vmin", "vmax", "colorbar"):
            if getattr(args, name) not in (None, False):
                raise UsageError(f"argument --{name}: needs a scalar colouring (--color-by radius, x, y, z, values or a scalar of the file)")
    if args.vmin is not None and args.vmax is not None and args.vmin > args.vmax:
        raise UsageError(f"arguments --vmin/--vmax: vmin {args.vmin:g} > vmax {args.vmax:g}")
    if args.transparent and out is not None and str(out).lower().endswith((".jpg", ".jpeg")):
        raise UsageError(f"argument --transparent: {out} is JPEG, which has no alpha; write .png or .tiff")


def _camera_or_usage(fn):
    try:
        return fn()
    except ValueError as exc:
        raise UsageError(f"argument --eye: {exc}") from None


def _look_at(args, tubes, width, height):
    from ..camera import look_at_camera

    return look_at_camera(tubes, args.eye, args.target, args.up or (0.0, 0.0, 1.0), width=width, height=height, fov_y=args.fov)


def camera_from_args(args, tubes, width: int, height: int):
    """The camera the options give for `tubes` and a `width` x `height` image."""
    from ..camera import frame_camera, orbit_direction, standard_camera

    view = args.view or "far"
    if args.eye is not None:
        return _camera_or_usage(lambda: _look_at(args, tubes, width, height))
    if args.standard_view is not None:
        return standard_camera(tubes, args.standard_view, view=view, width=width, height=height, fov_y=args.fov)
    angle = ANGLE if args.angle is None else args.angle
    elevation = ELEVATION_DEFAULT if args.elevation is None else args.elevation
    return frame_camera(tubes, orbit_direction(angle, elevation), view=view, width=width, height=height, fov_y=args.fov)


def style_from_args(args):
    from .._style import Style

    return Style(aa=args.aa, darkening=args.darkening, darkening_radius=args.darkening_radius, outline=args.outline, outline_color=tuple(args.outline_color),
                 background=tuple(args.background), transparent=bool(args.transparent), footprint=args.footprint)


def load_values(path, count: int):
    """One finite number per node from `.npy` or text (whitespace or commas); ValueError naming the problem."""
    import numpy as np

    try:
        v = np.load(path, allow_pickle=False) if str(path).lower().endswith(".npy") else np.loadtxt(path, delimiter="," if str(path).lower().endswith(".csv") else None, ndmin=1)
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read values from {path}: {exc}") from None
    v = np.asarray(v, np.float64).reshape(-1) if np.ndim(v) == 2 and 1 in np.shape(v) else np.asarray(v, np.float64)
    if v.shape != (count,):
        raise ValueError(f"{path} holds {v.size} values in shape {v.shape}; the tubes have {count} nodes (one value per node)")
    return v


def color_tubes(args, tubes):
    """The tubes coloured as the options say, and the colour bar's (cmap, vmin, vmax, label)
    (None unless --colorbar)."""
    from .._colors import color_by, color_range, direction_colors, node_scalar

    if args.color_by == "file":
        return tubes, None
    if args.color_by == "direction":
        return direction_colors(tubes), None
    if args.color_by == "values":
        values = load_values(args.values, tubes.num_nodes)
    elif args.color_by in COLOR_BY:
        values = node_scalar(tubes, args.color_by)
    elif args.color_by in tubes.value_names:
        values = tubes.value(args.color_by)
    else:
        known = ", ".join(tubes.value_names) or "none"
        raise UsageError(f"argument --color-by: {args.color_by!r} is neither a colouring ({', '.join(COLOR_BY)}) nor a scalar of the tubes (they have: {known})")
    cmap = args.cmap or "viridis"
    lo, hi = color_range(values, args.vmin, args.vmax)
    label = Path(args.values).stem if args.color_by == "values" else args.color_by
    return color_by(tubes, values, cmap, lo, hi), ((cmap, lo, hi, label) if args.colorbar else None)


def with_colorbar(image, bar, style):
    """`image` (RGB, or RGBA when transparent) with the colour bar `bar` = (cmap, vmin, vmax, label) beside it."""
    from .._colors import beside, colorbar

    if bar is None:
        return image
    cmap, lo, hi, label = bar
    return beside(image, colorbar(cmap, lo, hi, image.shape[0], label=label, background=style.background, transparent=style.transparent))
