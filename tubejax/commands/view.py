"""`tubejax view [TUBES]`: interactive GLSL viewer (glfw window, the paper's pipeline).

Mouse: drag to orbit, wheel to zoom. Keys: B toggles the box wireframe, + / - change the
root finder's iteration count (halvings of each root search for the default method,
cubic; marching steps for sphere_tracing), arrow keys orbit, I / O zoom in / out, R resets
the view, Esc or Q quits. Needs a display (X11 or Wayland) and an OpenGL 4.3 driver;
without one it exits with a one-line message. `--keys` presses keys before the first frame
(scripted views, tests): characters b + - r i o and < > ^ v for the arrows.

The camera and image options are `tubejax render`'s: the view starts on the orbit, standard
view or eye they give and orbits about its up direction; the image options (defaults: 4x
supersampling, depth darkening, 1-pixel footprint) are drawn offscreen and shown in the
window (`--aa none --darkening 0 --footprint 0` draws straight into the window, fastest).
"""

from __future__ import annotations

import argparse
import os
import time

from ._args import COUNT, UsageError, add_common, add_input, add_output, number
from ._image import add_camera_options, add_style_options, check_options, color_tubes, style_from_args, with_colorbar
from ._method import add_method_options, method_and_iterations


def register(sub) -> None:
    from ..io import IMAGE_FORMATS, LOADERS

    p = sub.add_parser("view", help="interactive viewer window (orbit, zoom, boxes, iterations)", description=__doc__)
    add_input(p, "tubes", nargs="?", metavar="TUBES", formats=LOADERS, what="tube file", help="tube file (default: the embedded default scene)")
    p.add_argument("--size", type=number(1, 16384, integer=True), nargs=2, default=(960, 720), metavar=("W", "H"), help="window size in pixels (default: 960 720)")
    add_method_options(p)
    p.add_argument("--frames", type=COUNT, default=None, help="close after this many frames (for tests and scripts)")
    add_output(p, "--snapshot", metavar="IMAGE", formats=IMAGE_FORMATS, what="image", help="write the last frame to this image on exit (needs --frames)")
    p.add_argument("--boxes", action="store_true", help="start with the box wireframe on")
    p.add_argument("--keys", default="", help="keys to press before the first frame: b + - r i o < > ^ v")
    add_camera_options(p, orbit_help="starting orbit")
    add_style_options(p)
    add_common(p, jax=False, progress=False)
    p.set_defaults(func=run, check=check)


#: Key actions by name (the --keys characters); the glfw key codes map onto them in `run`.
ACTIONS = {
    "b": lambda st, ui: ui.__setitem__("boxes", not ui["boxes"]),
    "+": lambda st, ui: ui.__setitem__("iterations", min(ui["iterations"] + 1, 64)),
    "-": lambda st, ui: ui.__setitem__("iterations", max(ui["iterations"] - 1, 1)),
    "r": lambda st, ui: st.reset(),
    "i": lambda st, ui: st.scroll(1),
    "o": lambda st, ui: st.scroll(-1),
    "<": lambda st, ui: st.rotate(-25, 0),
    ">": lambda st, ui: st.rotate(25, 0),
    "^": lambda st, ui: st.rotate(0, 25),
    "v": lambda st, ui: st.rotate(0, -25),
}


class OrbitState:
    """Orbit camera state: `angle` about `up` and `elevation` above the orbit plane (degrees,
    in the frame of `tubejax.camera.orbit_direction` when up is +z), `zoom` scales the start
    distance (the far fit of `tubejax.camera.fit_distance`, 1/3 of it for close, or the
    given eye's)."""

    def __init__(self, tubes, fov_y=45.0, *, direction=None, up=(0.0, 0.0, 1.0), target=None, distance=None, close=False):
        import numpy as np

        from ..camera import bounding_sphere, orbit_direction

        self.centre, self.radius = bounding_sphere(tubes)
        if target is not None:
            self.centre = np.asarray(target, np.float64)
        self.fov_y = fov_y
        self.up = np.asarray(up, np.float64) / np.linalg.norm(up)
        e1 = np.array([1.0, 0.0, 0.0]) if abs(self.up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 -= self.up * (e1 @ self.up)
        self.e1 = e1 / np.linalg.norm(e1)
        self.e2 = np.cross(self.up, self.e1)
        d = orbit_direction(30.0, 20.0) if direction is None else np.asarray(direction, np.float64) / np.linalg.norm(direction)
        self.distance = distance
        self.scale = 1 / 3 if close else 1.0
        self.start = (float(np.degrees(np.arctan2(d @ self.e2, d @ self.e1))), float(np.degrees(np.arcsin(np.clip(d @ self.up, -1, 1)))))
        self.reset()

    @classmethod
    def from_args(cls, args, tubes):
        """The start of `tubejax view`'s camera options (as `render` frames them)."""
        import numpy as np

        from ..camera import STANDARD_VIEWS, orbit_direction
        from ._image import ANGLE, ELEVATION_DEFAULT

        close = args.view == "close"
        if args.eye is not None:
            state = cls(tubes, args.fov, up=args.up or (0.0, 0.0, 1.0), target=args.target)
            d = np.asarray(args.eye, np.float64) - state.centre
            return cls(tubes, args.fov, direction=d, up=state.up, target=state.centre, distance=float(np.linalg.norm(d)))
        if args.standard_view is not None:
            direction, up = STANDARD_VIEWS[args.standard_view]
            return cls(tubes, args.fov, direction=direction, up=up, close=close)
        angle = ANGLE if args.angle is None else args.angle
        elevation = ELEVATION_DEFAULT if args.elevation is None else args.elevation
        return cls(tubes, args.fov, direction=orbit_direction(angle, elevation), close=close)

    def reset(self):
        (self.angle, self.elevation), self.zoom = self.start, 1.0

    def rotate(self, dx, dy):
        self.angle -= 0.4 * dx
        self.elevation = max(-89.0, min(89.0, self.elevation + 0.4 * dy))

    def scroll(self, dy):
        self.zoom = max(0.05, min(20.0, self.zoom * 0.9**dy))

    def camera(self, width, height):
        import numpy as np

        from ..camera import Camera, fit_distance

        base = self.distance if self.distance is not None else fit_distance(self.radius, self.fov_y, width, height) * self.scale
        dist = base * self.zoom
        a, e = np.radians(self.angle), np.radians(self.elevation)
        direction = np.cos(e) * (np.cos(a) * self.e1 + np.sin(a) * self.e2) + np.sin(e) * self.up
        eye = self.centre + dist * direction
        return Camera(eye=tuple(eye), target=tuple(self.centre), up=tuple(self.up), fov_y=self.fov_y, width=width, height=height, near=dist * 1e-3, far=dist * 4 + self.radius)


def _open_window(width, height, title):
    """A glfw window with a current OpenGL 4.3 core context; RuntimeError (one line) otherwise."""
    try:
        import glfw
    except ImportError as exc:
        raise RuntimeError(f"the viewer needs the glfw package (pip install 'tubejax[view]'): {exc}") from exc
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RuntimeError("no display to open a window on (DISPLAY and WAYLAND_DISPLAY are unset); use `tubejax render` for headless images, or run under xvfb-run")
    glfw.ERROR_REPORTING = "ignore"
    if not glfw.init():
        raise RuntimeError(f"could not initialise GLFW on display {os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')!r} (is the X server running?)")
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 4)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
    glfw.window_hint(glfw.DEPTH_BITS, 24)
    window = glfw.create_window(width, height, title, None, None)
    if not window:
        glfw.terminate()
        raise RuntimeError("could not open a window with an OpenGL 4.3 core context (driver too old, or no GLX/EGL for this display)")
    glfw.make_context_current(window)
    glfw.swap_interval(1)
    return glfw, window


def check(args) -> None:
    method_and_iterations(args, glsl=True)
    if args.snapshot and args.frames is None:
        raise UsageError("argument --snapshot: needs --frames (the frame to save is the last one)")
    check_options(args, out=args.snapshot)
    bad = sorted(set(args.keys) - set(ACTIONS))
    if bad:
        raise UsageError(f"argument --keys: unknown key(s) {''.join(bad)!r}; known: {' '.join(ACTIONS)}")


def _show(ctx, color, cache):
    """Copy an `(H, W, 3)` image into the window's framebuffer (a texture, then a blit)."""
    import numpy as np

    h, w = color.shape[:2]
    if cache.get("size") != (w, h):
        for k in ("fbo", "tex"):
            if k in cache:
                cache[k].release()
        cache["tex"] = ctx.texture((w, h), 4)
        cache["fbo"] = ctx.framebuffer(color_attachments=[cache["tex"]])
        cache["size"] = (w, h)
    rgba = np.concatenate([color, np.ones_like(color[..., :1])], -1)[::-1]
    cache["tex"].write(np.ascontiguousarray((np.clip(rgba, 0, 1) * 255 + 0.5).astype(np.uint8)).tobytes())
    ctx.copy_framebuffer(ctx.screen, cache["fbo"])
    ctx.screen.use()
    ctx.viewport = (0, 0, w, h)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import datasets, load
    from ..io import save_image

    method, iterations = method_and_iterations(args, glsl=True)
    w, h = args.size
    tubes = datasets.default_scene() if args.tubes is None else load(args.tubes)
    tubes, bar = color_tubes(args, tubes)
    style = style_from_args(args)
    direct = not style.post  # nothing to finish: draw into the window
    glfw, window = _open_window(w, h, "tubejax view")
    try:
        import moderngl

        from ..gl import TubeRenderer

        ctx = moderngl.create_context(require=430)
        side = ctx.info["GL_MAX_TEXTURE_SIZE"]  # (an EGL context for the check would break GLX here)
        if style.factor * max(w, h) > side:
            raise UsageError(f"argument --size: {w}x{h} with --aa {style.aa} is drawn at {style.factor}x, beyond the GL driver's GL_MAX_TEXTURE_SIZE of {side}")
        renderer = TubeRenderer(tubes, ctx=ctx, method=method, style=style)
        state = OrbitState.from_args(args, tubes)
        shown_image = {}
        ui = {"boxes": bool(args.boxes), "iterations": iterations, "drag": None}

        keymap = {
            glfw.KEY_B: "b", glfw.KEY_EQUAL: "+", glfw.KEY_KP_ADD: "+", glfw.KEY_MINUS: "-", glfw.KEY_KP_SUBTRACT: "-",
            glfw.KEY_R: "r", glfw.KEY_I: "i", glfw.KEY_O: "o", glfw.KEY_LEFT: "<", glfw.KEY_RIGHT: ">", glfw.KEY_UP: "^", glfw.KEY_DOWN: "v",
        }  # fmt: skip

        def on_key(win, key, scancode, action, mods):
            if action not in (glfw.PRESS, glfw.REPEAT):
                return
            if key in (glfw.KEY_ESCAPE, glfw.KEY_Q):
                glfw.set_window_should_close(win, True)
            elif key in keymap:
                ACTIONS[keymap[key]](state, ui)

        def on_button(win, button, action, mods):
            if button == glfw.MOUSE_BUTTON_LEFT:
                ui["drag"] = glfw.get_cursor_pos(win) if action == glfw.PRESS else None

        def on_cursor(win, x, y):
            if ui["drag"] is not None:
                x0, y0 = ui["drag"]
                state.rotate(x - x0, y - y0)
                ui["drag"] = (x, y)

        glfw.set_key_callback(window, on_key)
        glfw.set_mouse_button_callback(window, on_button)
        glfw.set_cursor_pos_callback(window, on_cursor)
        glfw.set_scroll_callback(window, lambda win, dx, dy: state.scroll(dy))
        for k in args.keys:
            ACTIONS[k](state, ui)

        frames, t_last, shown = 0, time.perf_counter(), 0
        fw, fh = glfw.get_framebuffer_size(window)
        while not glfw.window_should_close(window) and (args.frames is None or frames < args.frames):
            fw, fh = glfw.get_framebuffer_size(window)
            if fw > 0 and fh > 0:
                cam = state.camera(fw, fh)
                last = args.snapshot and args.frames is not None and frames == args.frames - 1
                if direct:
                    ctx.screen.use()
                    ctx.viewport = (0, 0, fw, fh)
                    ctx.clear(*style.background, 1.0, depth=1.0)
                    renderer.draw(cam, iterations=ui["iterations"], boxes=ui["boxes"], size=(fw, fh), box_color=(0.45, 0.45, 0.5))
                else:
                    image = renderer.render(cam, iterations=ui["iterations"])
                    _show(ctx, image.color, shown_image)
                    if ui["boxes"]:
                        renderer.draw_boxes(cam, size=(fw, fh), box_color=(0.45, 0.45, 0.5))
                if last:
                    ctx.finish()
                    screen = np.frombuffer(ctx.screen.read(viewport=(0, 0, fw, fh), components=3), np.uint8).reshape(fh, fw, 3)[::-1] / 255.0
                    if style.transparent and not ui["boxes"]:
                        screen = image.rgba
                    save_image(args.snapshot, with_colorbar(screen, bar, style))
                glfw.swap_buffers(window)
            glfw.poll_events()
            frames += 1
            now = time.perf_counter()
            if now - t_last > 0.5:
                fps = (frames - shown) / (now - t_last)
                glfw.set_window_title(window, f"tubejax view: {tubes.num_segments} segments, {ui['iterations']} iterations, boxes {'on' if ui['boxes'] else 'off'}, {fps:.1f} fps")
                t_last, shown = now, frames
        renderer.release()
        if args.snapshot:
            print(f"wrote {args.snapshot} ({fw}x{fh}, frame {frames}, {ui['iterations']} iterations, boxes {'on' if ui['boxes'] else 'off'}, angle {state.angle:g}, elevation {state.elevation:g}, zoom {state.zoom:g})")
    finally:
        glfw.destroy_window(window)
        glfw.terminate()
    return 0
