"""`tubejax view [TUBES]`: interactive GLSL viewer (glfw window, the paper's pipeline).

Mouse: drag to orbit, wheel to zoom. Keys: B toggles the box wireframe, + / - change the
root finder's iteration count (halvings of each root search for the default method,
cubic; marching steps for sphere_tracing), arrow keys orbit, I / O zoom in / out, R resets
the view, Esc or Q quits. Needs a display (X11 or Wayland) and an OpenGL 4.3 driver;
without one it exits with a one-line message. `--keys` presses keys before the first frame
(scripted views, tests): characters b + - r i o and < > ^ v for the arrows.
"""

from __future__ import annotations

import argparse
import os
import time

from ._args import COUNT, UsageError, add_common, add_input, add_output, number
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
    """Orbit camera state: angles in degrees, `zoom` scales the paper's far distance."""

    def __init__(self, tubes, fov_y=45.0):
        import numpy as np

        from ..camera import bounding_sphere

        self.centre, self.radius = bounding_sphere(tubes)
        self.fov_y = fov_y
        self.far_distance = self.radius / np.sin(np.radians(fov_y) / 2)
        self.reset()

    def reset(self):
        self.angle, self.elevation, self.zoom = 30.0, 20.0, 1.0

    def rotate(self, dx, dy):
        self.angle -= 0.4 * dx
        self.elevation = max(-89.0, min(89.0, self.elevation + 0.4 * dy))

    def scroll(self, dy):
        self.zoom = max(0.05, min(20.0, self.zoom * 0.9**dy))

    def camera(self, width, height):
        import numpy as np

        from ..camera import Camera

        dist = self.far_distance * self.zoom
        a, e = np.radians(self.angle), np.radians(self.elevation)
        eye = self.centre + dist * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        return Camera(eye=tuple(eye), target=tuple(self.centre), fov_y=self.fov_y, width=width, height=height, near=dist * 1e-3, far=dist * 4 + self.radius)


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
    bad = sorted(set(args.keys) - set(ACTIONS))
    if bad:
        raise UsageError(f"argument --keys: unknown key(s) {''.join(bad)!r}; known: {' '.join(ACTIONS)}")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import datasets, load
    from .._constants import BACKGROUND
    from ..io import save_image

    method, iterations = method_and_iterations(args, glsl=True)
    w, h = args.size
    tubes = datasets.default_scene() if args.tubes is None else load(args.tubes)
    glfw, window = _open_window(w, h, "tubejax view")
    try:
        import moderngl

        from ..gl import TubeRenderer

        ctx = moderngl.create_context(require=430)
        renderer = TubeRenderer(tubes, ctx=ctx, method=method)
        state = OrbitState(tubes)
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
                ctx.screen.use()
                ctx.viewport = (0, 0, fw, fh)
                ctx.clear(*BACKGROUND, 1.0, depth=1.0)
                renderer.draw(cam, iterations=ui["iterations"], boxes=ui["boxes"], size=(fw, fh), box_color=(0.45, 0.45, 0.5))
                if args.snapshot and args.frames is not None and frames == args.frames - 1:
                    ctx.finish()
                    img = np.frombuffer(ctx.screen.read(viewport=(0, 0, fw, fh), components=3), np.uint8).reshape(fh, fw, 3)[::-1]
                    save_image(args.snapshot, img / 255.0)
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
