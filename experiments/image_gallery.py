"""The README's pictures and what the image options cost: a fitted tractogram in
direction-encoded colour, a furball, and tubejax beside pyvista's `tube()` (vtkTubeFilter)
on the same camera.

    python experiments/image_gallery.py [--quick] [--seed 0] [--out experiments/out/image_gallery.json]

Writes `docs/img/tractogram.png`, `docs/img/furball.png`, `docs/img/compare.png` and the
JSON (config, seed, git revision, versions, load average; wall and CPU seconds per image
of every option and of the command line's default style, and their ratios to the plain
image: one process, interleaved rounds, best of `ROUNDS`; the pyvista comparison's times).
pyvista renders offscreen through VTK's EGL window (Mesa llvmpipe here); without pyvista
the comparison is left out and the JSON says so.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

from _common import metadata, out_path, parser, save_figure, write_json  # noqa: E402
from _docs import block, load_range, num, table  # noqa: E402

IMG = ROOT / "docs" / "img"
ROUNDS = 5


def fitted_tractogram(seed: int, quick: bool):
    """The tractography-like streamlines of `tubejax.flows`, fitted under 0.25 mm."""
    from tubejax import fit, flows

    lines = flows.tractography(100, 5000, seed=seed) if quick else flows.tractography(seed=seed)
    red = fit.fit(lines, 0.25)
    return red.tubes, {"streamlines": len(lines), "points": lines.num_points, "segments": red.num_segments, "tolerance_mm": 0.25, "fit_seconds": red.seconds}


def timings(tubes, cam, styles: dict, rounds: int = ROUNDS, renderer=None) -> dict:
    """Best-of-`rounds` wall seconds and CPU seconds (this process, every llvmpipe thread:
    what the image costs, less disturbed by other jobs on a shared machine) per rendered
    image (draw, read back, finish) for each style, the styles interleaved in every round.
    `renderer`: the renderer class (default `tubejax.gl.TubeRenderer`)."""
    from tubejax.gl import TubeRenderer

    r = (renderer or TubeRenderer)(tubes)
    for s in styles.values():  # compile every variant first
        r.render(cam, style=s)
    wall = {k: np.inf for k in styles}
    cpu = dict(wall)
    for _ in range(rounds):
        for k, s in styles.items():
            r.render(cam, style=s)  # the same geometry (footprint) as the timed frame
            t0, c0 = time.perf_counter(), time.process_time()
            r.render(cam, style=s)
            wall[k] = min(wall[k], time.perf_counter() - t0)
            cpu[k] = min(cpu[k], time.process_time() - c0)
    r.release()
    return {"wall": wall, "cpu": cpu}


def chains(tubes, per_segment: int = 8):
    """Dense polylines (points, radii, colours) along the tubes' node chains, from the cubic
    Hermite splines (for tessellating renderers)."""
    from tubejax.reference import hermite

    seg = np.asarray(tubes.segments)
    p, m = np.asarray(tubes.position, np.float64), np.asarray(tubes.tangent, np.float64)
    r, dr = np.asarray(tubes.radius, np.float64), np.asarray(tubes.radius_tangent, np.float64)
    c, dc = np.asarray(tubes.color, np.float64), np.asarray(tubes.color_tangent, np.float64)
    t = np.linspace(0, 1, per_segment + 1)[None, :-1]
    out, start = [], 0
    for k in range(1, len(seg) + 1):
        if k == len(seg) or seg[k, 0] != seg[k - 1, 1]:
            i, j = seg[start:k, 0], seg[start:k, 1]
            tt = np.repeat(t, len(i), 0)
            pts = np.concatenate([hermite(p[i], m[i], p[j], m[j], tt).reshape(-1, 3), p[j[-1:]]])
            rad = np.concatenate([hermite(r[i], dr[i], r[j], dr[j], tt).reshape(-1), r[j[-1:]]])
            col = np.concatenate([hermite(c[i], dc[i], c[j], dc[j], tt).reshape(-1, 3), c[j[-1:]]])
            out.append((pts, rad, np.clip(col, 0, 1)))
            start = k
    return out


def pyvista_image(tubes, cam):
    """pyvista's usual tube picture of the same set and camera: the dense chains through
    `PolyData.tube` (vtkTubeFilter, absolute radius from point data, pyvista's default sides),
    per-point RGB, smooth shading, the default lights and theme. (image, seconds to build
    the tubes, seconds per frame, triangles, theme's anti-aliasing)."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # headless
    import pyvista as pv

    t0 = time.perf_counter()
    meshes = []
    for pts, rad, col in chains(tubes):
        line = pv.lines_from_points(pts)
        line["radius"], line["rgb"] = rad, (col * 255).astype(np.uint8)
        meshes.append(line)
    lines = pv.merge(meshes)
    tube = lines.tube(scalars="radius", absolute=True)
    built = time.perf_counter() - t0
    p = pv.Plotter(off_screen=True, window_size=(cam.width, cam.height))
    p.add_mesh(tube, scalars="rgb", rgb=True, smooth_shading=True)
    p.set_background("white")
    p.camera.position, p.camera.focal_point, p.camera.up = cam.eye, cam.target, cam.up
    p.camera.view_angle = cam.fov_y
    p.camera.clipping_range = (cam.near, cam.far)
    p.screenshot(return_img=True)  # the first frame builds the GL buffers
    frame = np.inf
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        p.render()
        img = p.screenshot(return_img=True)
        frame = min(frame, time.perf_counter() - t0)
    tris = int(tube.triangulate().n_cells)
    aa = str(pv.global_theme.anti_aliasing)
    p.close()
    return img[..., :3] / 255.0, built, frame, tris, aa


def panels(images, titles, path, crop, scale=3):
    """Images side by side with titles, and below them the same crop (rows r0:r1, columns
    c0:c1) of each enlarged `scale` times, nearest neighbour, to show the pixels."""
    import matplotlib.pyplot as plt

    h, w = images[0].shape[:2]
    r0, r1, c0, c1 = crop
    ch = (r1 - r0) * w / (c1 - c0)  # the crop row's height at the panels' width
    fig = plt.figure(figsize=(len(images) * w / 100, (h + ch + 44) / 100), dpi=100)
    grid = fig.add_gridspec(2, len(images), height_ratios=[h, ch], left=0.004, right=0.996, top=1 - 34 / (h + ch + 44), bottom=0.004, wspace=0.02, hspace=0.03)
    for k, (img, title) in enumerate(zip(images, titles)):
        top, bottom = fig.add_subplot(grid[0, k]), fig.add_subplot(grid[1, k])
        top.imshow(img, interpolation="nearest")
        top.set_title(title, fontsize=7.5)
        top.add_patch(plt.Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0, r1 - r0, fill=False, lw=0.8, ec="0.35"))
        bottom.imshow(np.kron(img[r0:r1, c0:c1], np.ones((scale, scale, 1))), interpolation="nearest")
        for ax in (top, bottom):
            ax.set_axis_off()
    return save_figure(fig, path, dpi=100)


def trim(image, margin: int = 8):
    """`image` without the rows of pure background (white) above and below its content."""
    rows = np.flatnonzero((image < 1).any(axis=(1, 2)))
    if rows.size == 0:
        return image
    return image[max(0, rows[0] - margin) : rows[-1] + 1 + margin]


def busiest(mask, h, w):
    """The h x w window (r0, r1, c0, c1) holding most of `mask (H, W)` (any pixel of any channel)."""
    from scipy.ndimage import uniform_filter

    m = uniform_filter(mask.any(-1).astype(float), (h, w), mode="constant")
    r, c = np.unravel_index(np.argmax(m), m.shape)
    r0, c0 = int(np.clip(r - h // 2, 0, mask.shape[0] - h)), int(np.clip(c - w // 2, 0, mask.shape[1] - w))
    return r0, r0 + h, c0, c0 + w


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    from tubejax import Style, datasets, direction_colors, orbit_camera, standard_camera
    from tubejax import DISPLAY_STYLE as DISPLAY
    from tubejax.gl import render_gl
    from tubejax.io import save_image

    side = 256 if quick else 320
    res = metadata({"quick": quick, "side": side, "rounds": ROUNDS}, seed)
    res["load_average_start"] = os.getloadavg()
    IMG.mkdir(parents=True, exist_ok=True)

    # A fitted tractogram, direction-encoded: sagittal and an oblique view.
    tract, info = fitted_tractogram(seed, quick)
    tract = direction_colors(tract)
    res["tractogram"] = info
    views = [standard_camera(tract, "sagittal", width=side, height=side), orbit_camera(tract, angle=-120.0, elevation=25.0, width=side, height=side)]
    pics = [render_gl(tract, c, style=DISPLAY).color for c in views]
    save_image(IMG / "tractogram.png", trim(np.concatenate(pics, 1)))

    # The furball (OnTubeVis's generator size: 256 walks of 256 nodes), close.
    fur = datasets.furball(seed=seed) if not quick else datasets.furball(64, 64 * 128, seed=seed)
    cam = orbit_camera(fur, angle=30.0, view="close", width=side, height=side)
    t0 = time.perf_counter()
    save_image(IMG / "furball.png", render_gl(fur, cam, style=DISPLAY).color)
    res["furball"] = {"segments": fur.num_segments, "seconds": time.perf_counter() - t0}

    # What each image option costs (GLSL renderer, this machine).
    styles = {"none": Style(), "msaa4": Style(aa="msaa4"), "ssaa2": Style(aa="ssaa2"), "ssaa4": Style(aa="ssaa4"), "darkening 0.5": Style(darkening=0.5),
              "outline 1": Style(outline=1.0), "footprint 1": Style(footprint=1.0), f"default ({DISPLAY.aa}, darkening 0.5, footprint 1)": DISPLAY}
    res["cost"] = {}
    for name, tubes in (("default scene", datasets.default_scene()), (f"furball {fur.num_segments} segments", fur)):
        c = orbit_camera(tubes, angle=30.0, width=512, height=512)
        t = timings(tubes, c, styles)
        res["cost"][name] = {**t, "cpu_ratio_to_none": {k: v / t["cpu"]["none"] for k, v in t["cpu"].items()}, "wall_ratio_to_none": {k: v / t["wall"]["none"] for k, v in t["wall"].items()}}
        print(name, {k: f"{t['wall'][k]:.3f} s, cpu {v:.3f} s ({v / t['cpu']['none']:.2f}x)" for k, v in t["cpu"].items()})

    # Side by side with pyvista on one camera: the tractogram seen obliquely.
    cam = orbit_camera(tract, angle=-120.0, elevation=25.0, width=side, height=side)
    shots = {}
    for name, style in (("plain", Style()), ("default", DISPLAY), ("outline", dataclasses.replace(DISPLAY, outline=1.0))):
        t0 = time.perf_counter()
        shots[name] = render_gl(tract, cam, style=style).color
        res.setdefault("compare", {})[f"{name}_seconds"] = time.perf_counter() - t0
    images = [shots["plain"], shots["default"], shots["outline"]]
    titles = ["tubejax, exact (no AA, headlight)", "tubejax defaults: 2x2 supersampling,\ndepth darkening, 1-px footprint", "tubejax defaults + --outline 1"]
    try:
        pv_img, built, frame, tris, aa = pyvista_image(tract, cam)
        images.append(pv_img)
        titles.append(f"pyvista tube() (vtkTubeFilter):\n{tris / 1e6:.2f} M triangles")
        res["pyvista"] = {"triangles": tris, "tube_seconds": built, "frame_seconds": frame, "theme_anti_aliasing": aa}
    except ImportError as exc:
        res["pyvista"] = {"skipped": f"pyvista is not installed ({exc})"}
    panels(images, titles, IMG / "compare.png", crop=busiest(shots["plain"] < 0.99, side // 6, side // 3))
    res["load_average_end"] = os.getloadavg()
    print("wrote", write_json("image_gallery", res, out))
    return res


def cost_table(res: dict) -> str:
    """Per option and scene: best-of CPU seconds and the ratio to no option, then the range of
    wall over CPU time (the raster path's `image_gallery` and the compute frame's
    `compute_style_cost` alike)."""
    scenes = list(res["cost"])
    options = list(res["cost"][scenes[0]]["cpu"])
    head = ["option", *(h for s in scenes for h in (f"{s} CPU s", "ratio"))]
    rows = [[o, *(c for s in scenes for c in (num(res["cost"][s]["cpu"][o]), num(res["cost"][s]["cpu_ratio_to_none"][o], 3)))] for o in options]
    walls = [res["cost"][s]["wall"][o] / res["cost"][s]["cpu"][o] for s in scenes for o in options]
    return table(head, rows) + f"\n\nWall time was {min(walls):.1f} to {max(walls):.1f}x the CPU time."


@block("cost")
def doc_cost(res: dict) -> str:
    side = 512
    return (
        f"Cost, CPU seconds of this process (every llvmpipe thread) per {side} x {side} image (draw, read back, finish),\n"
        f"the options interleaved, best of {res['config']['rounds']} (`{res['command']}`, load average {load_range(res)}):\n\n" + cost_table(res)
    )


if __name__ == "__main__":
    args = parser(__doc__, record=True).parse_args()
    main(seed=args.seed, quick=args.quick, out=out_path(args, "image_gallery"))
