"""What the image options cost on the compute-shader frame renderer (`ComputeRenderer`,
glsl/render.comp), against its plain frame, as `image_gallery.py` measures the raster path.

    python experiments/compute_style_cost.py [--quick] [--seed 0] [--out experiments/out/compute_style_cost.json]

Best-of-5 CPU and wall seconds per 512 x 512 image (draw, read back, finish), the styles
interleaved in every round, for the default scene and a furball; "footprint 1, new camera"
alternates two cameras 0.01 degrees apart, so every frame rebuilds the raised nodes, pieces
and BVH (what an orbiting viewer pays), where "footprint 1" reuses them.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

from _common import metadata, out_path, parser, write_json  # noqa: E402
from _docs import block, load_range  # noqa: E402
from image_gallery import ROUNDS, cost_table, timings  # noqa: E402


def rebuild_seconds(tubes, cams, style, rounds: int = ROUNDS) -> dict:
    """Best-of-`rounds` CPU and wall seconds of a frame whose camera differs from the last one's."""
    from tubejax.gl import ComputeRenderer

    r = ComputeRenderer(tubes)
    r.render(cams[1], style=style)
    wall = cpu = np.inf
    for k in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        r.render(cams[k % 2], style=style)
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    r.release()
    return {"wall": wall, "cpu": cpu}


def main(*, seed: int = 0, quick: bool = False, out=None) -> dict:
    from tubejax import Style, datasets, orbit_camera
    from tubejax import DISPLAY_STYLE as DISPLAY
    from tubejax.gl import ComputeRenderer

    side = 256 if quick else 512
    res = metadata({"quick": quick, "side": side, "rounds": ROUNDS}, seed)
    res["load_average_start"] = os.getloadavg()
    styles = {"none": Style(), "msaa4": Style(aa="msaa4"), "ssaa2": Style(aa="ssaa2"), "darkening 0.5": Style(darkening=0.5), "footprint 1": Style(footprint=1.0), "default": DISPLAY}
    fur = datasets.furball(64, 64 * 64, seed=seed) if quick else datasets.furball(seed=seed)
    res["cost"] = {}
    for name, tubes in (("default scene", datasets.default_scene()), (f"furball {fur.num_segments} segments", fur)):
        cams = [orbit_camera(tubes, angle=a, width=side, height=side) for a in (30.0, 30.01)]
        t = timings(tubes, cams[0], styles, renderer=ComputeRenderer)
        new = rebuild_seconds(tubes, cams, Style(footprint=1.0))
        for kind in ("wall", "cpu"):
            t[kind]["footprint 1, new camera"] = new[kind]
        ratio = {k: v / t["cpu"]["none"] for k, v in t["cpu"].items()}
        res["cost"][name] = {**t, "cpu_ratio_to_none": ratio}
        print(name, f"none {t['cpu']['none']:.3f} s CPU;", {k: f"{v:.2f}x" for k, v in ratio.items()})
    res["load_average_end"] = os.getloadavg()
    print("wrote", write_json("compute_style_cost", res, out))
    return res


@block("cost")
def doc_cost(res: dict) -> str:
    side = res["config"]["side"]
    return (
        f"Cost, CPU seconds of a {side} x {side} image and the ratio to the plain compute frame (`{res['command']}`,\n"
        f"best of {res['config']['rounds']}, interleaved, load average {load_range(res)}):\n\n" + cost_table(res)
    )


if __name__ == "__main__":
    args = parser(__doc__, record=True).parse_args()
    main(seed=args.seed, quick=args.quick, out=out_path(args, "compute_style_cost"))
