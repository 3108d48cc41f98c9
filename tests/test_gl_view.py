"""`tubejax view` for real, in a virtual X server (Xvfb): it opens a window, draws frames,
reads the last one back and closes; the frame matches the offscreen renderer's image."""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.gl

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def display(tmp_path_factory):
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("Xvfb is not installed (bash scripts/install.sh --test installs Debian's xvfb)")
    # Xvfb's log goes to a file: its keymap warnings would fill (and block) a pipe.
    log = tmp_path_factory.mktemp("xvfb") / "xvfb.log"
    r, w = os.pipe()
    with open(log, "w") as fh:
        proc = subprocess.Popen([xvfb, "-displayfd", str(w), "-screen", "0", "320x240x24", "-nolisten", "tcp", "-noreset"], pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=fh)
    os.close(w)
    ready, _, _ = select.select([r], [], [], 20)
    num = os.read(r, 64).decode().strip() if ready else ""
    if not num:
        proc.kill()
        os.close(r)
        pytest.skip(f"Xvfb could not start: {log.read_text()[-300:]}")
    yield f":{num}"
    proc.terminate()
    proc.wait(10)
    os.close(r)  # open until here: Xvfb may write the display number again


def view(display, *args, timeout=180):
    env = dict(os.environ, DISPLAY=display, PYTHONPATH=str(ROOT))
    env.pop("WAYLAND_DISPLAY", None)
    return subprocess.run([sys.executable, "-m", "tubejax", "view", *args], capture_output=True, text=True, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from tubejax import datasets, save

    path = tmp_path_factory.mktemp("view") / "helix.npz"
    save(path, datasets.helix(n_segments=24, turns=2, radius=0.2, radius_variation=0.4))
    return path


def test_viewer_draws_reads_back_and_takes_keys(display, scene, tmp_path):
    from PIL import Image

    from tubejax import load
    from tubejax.commands.view import OrbitState
    from tubejax.gl import render_gl

    plain, boxed, styled = tmp_path / "plain.png", tmp_path / "boxed.png", tmp_path / "styled.png"
    exact = ("--aa", "none", "--darkening", "0", "--footprint", "0")  # nothing to finish: drawn into the window
    res = view(display, str(scene), "--size", "160", "120", "--frames", "4", "--snapshot", str(plain), "--keys", ">i", *exact)
    assert res.returncode == 0, res.stderr
    assert "8 iterations, boxes off" in res.stdout  # the default method's (cubic: CUBIC_ITERATIONS)
    img = np.asarray(Image.open(plain)).astype(np.float64) / 255
    assert img.shape == (120, 160, 3)
    # The same view offscreen (EGL): the window shows the same picture, to 8-bit rounding.
    tubes = load(scene)
    state = OrbitState(tubes)
    state.rotate(25, 0)
    state.scroll(1)
    ref = render_gl(tubes, state.camera(160, 120))
    assert ref.hit.mean() > 0.1
    assert np.mean(np.abs(img - ref.color).max(-1) > 3 / 255) < 0.005
    # Keys: boxes on, two iterations fewer; the wireframe shows.
    res = view(display, str(scene), "--size", "160", "120", "--frames", "2", "--snapshot", str(boxed), "--keys", ">ib--", *exact)
    assert res.returncode == 0, res.stderr
    assert "6 iterations, boxes on" in res.stdout
    b = np.asarray(Image.open(boxed)).astype(np.float64) / 255
    assert np.mean(np.abs(img - b).max(-1) > 0.08) > 0.02
    # The default image options (tubejax._style.DISPLAY) and a standard view: the window
    # shows the offscreen renderer's finished image.
    from tubejax._style import DISPLAY

    res = view(display, str(scene), "--size", "160", "120", "--frames", "2", "--snapshot", str(styled), "--standard-view", "front", "--keys", "i")
    assert res.returncode == 0, res.stderr
    s = np.asarray(Image.open(styled)).astype(np.float64) / 255
    state = OrbitState(tubes, direction=(0.0, 1.0, 0.0))
    state.scroll(1)
    ref = render_gl(tubes, state.camera(160, 120), style=DISPLAY)
    assert np.mean(np.abs(s - ref.color).max(-1) > 3 / 255) < 0.005
    assert np.mean(np.abs(s - img).max(-1) > 0.08) > 0.02  # another view


def test_viewer_without_display_is_one_line(scene):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(ROOT)
    res = subprocess.run([sys.executable, "-m", "tubejax", "view", str(scene)], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode != 0
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr and "display" in res.stderr


def test_viewer_bad_keys(display, scene):
    res = view(display, str(scene), "--keys", "bz")
    assert res.returncode == 2 and "unknown key" in res.stderr and "Traceback" not in res.stderr  # a wrong command line
