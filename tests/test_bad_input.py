"""Bad input and faults (issue 14): refused before any work, one line, nothing written.

Every case runs the command line in-process (`tubejax.cli.main`) in a folder of prepared
files and asserts the exit status (2: wrong command line, 1: bad data), that the one-line
message names the argument or record at fault, that there is no traceback, and that no
file in the folder was created, changed or removed (content hashes, mtimes, modes).
`test_held_out_bad_inputs` (slow) is a wider sweep over every sub-command.

Also here: outputs written together or not at all (`atomic_group`), with the umask's
permissions; Ctrl-C; far-from-origin scenes (float64 re-centring) in JAX and GLSL.
"""

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from tubejax import Tubes, datasets, io, orbit_camera, save, trace
from tubejax.constants import CUBIC_ITERATIONS
from tubejax.cli import main


def _snapshot(folder: Path) -> dict:
    out = {}
    for p in sorted(folder.rglob("*")):
        st = p.lstat()
        key = str(p.relative_to(folder))
        kind = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() and not p.is_symlink() else "not a regular file"
        out[key] = (kind, st.st_mtime_ns, st.st_mode)
    return out


@pytest.fixture(scope="module")
def scene():
    tubes = datasets.helix(n_segments=8, radius=0.2)
    cam = orbit_camera(tubes, width=4, height=4)
    o, d = cam.rays(np.float32)
    return tubes, o, d


@pytest.fixture
def folder(tmp_path, scene):
    """Good and bad input files, plus existing outputs that must survive."""
    tubes, o, d = scene
    f = tmp_path / "f"
    f.mkdir()
    save(f / "T.npz", tubes)
    np.savez(f / "R.npz", origin=o, direction=d)
    (f / "P.csv").write_text("tube,x,y,z\n" + "".join(f"{k},{i},{0.1 * i * i},{k}\n" for k in range(2) for i in range(6)))
    c = dict(origin=[[-5.0, 0.2, 0.0]], direction=[[1.0, 0.0, 0.0]], control=[[[0, -1, 0], [0, 0, 0], [0, 1, 0]]], control_radius=[[0.5, 0.5, 0.5]])
    np.savez(f / "C.npz", **{k: np.asarray(v, float) for k, v in c.items()})
    # bad data
    (f / "empty.npz").write_bytes(b"")
    (f / "text.npz").write_text("origin,direction\n0,0,0,1,0,0\n")
    np.save(f / "lone.npy", np.zeros((2, 3)))
    os.rename(f / "lone.npy", f / "lone.npz")
    np.savez(f / "norays.npz", origin=np.zeros((0, 3)), direction=np.zeros((0, 3)))
    np.savez(f / "nodir.npz", origin=o)
    np.savez(f / "flat.npz", origin=o[:, :2], direction=d[:, :2])
    np.savez(f / "mismatch.npz", origin=o, direction=d[:-1])
    np.savez(f / "nanray.npz", origin=np.where(np.arange(len(o))[:, None] == 3, np.nan, o), direction=d)
    np.savez(f / "zerodir.npz", origin=o, direction=np.where(np.arange(len(o))[:, None] == 2, 0.0, d))
    np.savez(f / "objects.npz", origin=np.array([None, 1], dtype=object), direction=d)
    data = (f / "T.npz").read_bytes()
    (f / "trunc.npz").write_bytes(data[: len(data) // 2])
    arrays = {k: np.asarray(getattr(tubes, k)) for k in io.REQUIRED_KEYS}
    np.savez(f / "negr.npz", **{**arrays, "radius": np.where(np.arange(tubes.num_nodes) == 4, -0.1, arrays["radius"])})
    np.savez(f / "nanpos.npz", **{**arrays, "position": np.where(np.arange(tubes.num_nodes)[:, None] == 2, np.nan, arrays["position"])})
    np.savez(f / "c0.npz", **{k: np.zeros((0,) + np.shape(v)[1:]) for k, v in c.items()})
    np.savez(f / "cneg.npz", **{**{k: np.asarray(v, float) for k, v in c.items()}, "control_radius": np.array([[-0.5, 0.5, 0.5]])})
    np.savez(f / "corigin.npz", **{**{k: np.repeat(np.asarray(v, float), 3, 0) for k, v in c.items()}, "origin": np.zeros((2, 3))})
    (f / "one.csv").write_text("tube,x,y,z\n0,0,0,0\n1,0,0,0\n1,1,0,0\n")
    (f / "scene.vtk").write_text("vtk")
    (f / "sub").mkdir()
    # outputs of earlier runs
    (f / "old.png").write_bytes(b"an older image")
    (f / "old.npz").write_bytes(b"an older npz")
    (f / "old.json").write_text("{}")
    ro = f / "readonly.png"
    ro.write_bytes(b"read-only")
    ro.chmod(0o444)
    os.symlink("/dev/null", f / "null.png")
    return f


#: (id, argv with {f} = the folder, exit status, text the message must hold).
CASES = [
    # numbers out of range
    ("fov-0", "render --backend jax --fov 0", 2, "argument --fov: must be a number in [0.01, 180), got '0'"),
    ("fov-180", "render --backend jax --fov 180", 2, "argument --fov"),
    ("fov-negative", "render --backend jax --fov -30", 2, "argument --fov"),
    ("fov-nan", "render --backend jax --fov nan", 2, "argument --fov"),
    ("angle-nan", "render --backend jax --angle nan", 2, "argument --angle: must be a number, got 'nan'"),
    ("elevation-100", "render --backend jax --elevation 100", 2, "argument --elevation: must be a number in [-90, 90]"),
    ("size-0", "render --backend jax --size 0 10", 2, "argument --size"),
    ("size-huge-jax", "render --backend jax --size 100000 100000", 2, "argument --size: 100000x100000"),
    ("size-memory-jax", "render --backend jax --size 40000 40000 --aa none", 2, "GiB are available"),
    ("iterations-0", "render --backend jax --iterations 0", 2, "argument --iterations: must be an integer in [1, 1000]"),
    ("adaptive-0", "render --backend jax --adaptive 0", 2, "argument --adaptive: must be a number > 0"),
    ("adaptive-newton", "render --backend jax --adaptive 0.5 --method newton", 2, "argument --adaptive"),
    ("near-nan", "trace {f}/T.npz --rays {f}/R.npz --out {f}/h.npz --near nan", 2, "argument --near: must be a number >= 0, got 'nan'"),
    ("near-negative", "trace {f}/T.npz --rays {f}/R.npz --out {f}/h.npz --near -1", 2, "argument --near"),
    ("bench-rays-0", "bench trace --rays 0", 2, "argument --rays: must be an integer in [1,"),
    ("bench-rays-negative", "bench trace --rays -5", 2, "argument --rays"),
    ("bench-pairs-0", "bench intersect --pairs 0", 2, "argument --pairs"),
    ("bench-frames-0", "bench render --frames 0", 2, "argument --frames"),
    ("bench-foreign-option", "bench intersect --rays 5", 2, "argument --rays: not an option of bench intersect"),
    ("study-count-0", "study roots --count 0 --out {f}/run", 2, "argument --count"),
    ("study-chunk-0", "study roots --chunk 0 --out {f}/run", 2, "argument --chunk"),
    ("fit-tol-nan", "fit {f}/P.csv --tol nan --out {f}/fit.npz", 2, "argument --tol: must be a number > 0"),
    ("view-frames-0", "view --frames 0", 2, "argument --frames"),
    # paths
    ("out-is-folder", "trace {f}/T.npz --rays {f}/R.npz --out {f}/sub", 2, "is a folder"),
    ("out-exists", "render --backend jax --out {f}/old.png", 2, "old.png exists; pass --force"),
    ("out-read-only", "render --backend jax --out {f}/readonly.png", 2, "readonly.png exists"),
    ("out-is-input", "trace {f}/T.npz --rays {f}/R.npz --out {f}/R.npz", 2, "is also the input --rays"),
    ("out-under-a-file", "render --backend jax --out {f}/P.csv/x.png", 2, "P.csv is a file, not a folder"),
    ("out-unwritable", "render --backend jax --out /proc/tubejax.png", 2, "cannot write into folder /proc"),
    ("out-special", "render --backend jax --out {f}/null.png --force", 2, "null.png exists and is not a regular file"),
    ("out-jpg2", "render --backend jax --out {f}/x.jpg2", 2, "the extension must be one of .png, .jpg"),
    ("buffers-ext", "render --backend jax --out {f}/x.png --buffers {f}/x.txt", 2, "argument --buffers"),
    ("buffers-exists", "render --backend jax --out {f}/x.png --buffers {f}/old.npz", 2, "argument --buffers: {f}/old.npz exists"),
    ("report-exists", "fit {f}/P.csv --tol 0.1 --out {f}/fit.npz --report {f}/old.json", 2, "argument --report"),
    ("study-out-is-file", "study roots --out {f}/T.npz", 2, "exists and is not a folder"),
    ("study-json-exists", "study roots {f}/C.npz --json {f}/old.json", 2, "argument --json: {f}/old.json exists"),
    ("input-missing", "render {f}/missing.npz --backend jax", 2, "no such tube file"),
    ("input-folder", "render {f}/sub --backend jax", 2, "is a folder, not a tube file"),
    ("input-extension", "render {f}/scene.vtk --backend jax", 2, "unknown extension '.vtk'"),
    ("rays-missing", "trace {f}/T.npz --rays {f}/nope.npz --out {f}/h.npz", 2, "no such ray file"),
    # bad data
    ("rays-empty-file", "trace {f}/T.npz --rays {f}/empty.npz --out {f}/h.npz", 1, "empty.npz: empty file"),
    ("rays-none", "trace {f}/T.npz --rays {f}/norays.npz --out {f}/h.npz", 1, "norays.npz: no rays"),
    ("rays-text", "trace {f}/T.npz --rays {f}/text.npz --out {f}/h.npz", 1, "text.npz: not an .npz archive"),
    ("rays-npy", "trace {f}/T.npz --rays {f}/lone.npz --out {f}/h.npz", 1, "a single .npy array"),
    ("rays-no-direction", "trace {f}/T.npz --rays {f}/nodir.npz --out {f}/h.npz", 1, "missing key(s) direction"),
    ("rays-shape", "trace {f}/T.npz --rays {f}/flat.npz --out {f}/h.npz", 1, "origin must be a numeric array of shape (R, 3)"),
    ("rays-nan", "trace {f}/T.npz --rays {f}/nanray.npz --out {f}/h.npz", 1, "origin of ray 3 is not finite"),
    ("rays-zero", "trace {f}/T.npz --rays {f}/zerodir.npz --out {f}/h.npz", 1, "direction of ray 2 is zero"),
    ("rays-objects", "trace {f}/T.npz --rays {f}/objects.npz --out {f}/h.npz", 1, "object arrays"),
    ("tubes-truncated", "render {f}/trunc.npz --backend jax", 1, "trunc.npz: truncated or damaged"),
    ("tubes-negative-radius", "render {f}/negr.npz --backend jax", 1, "radius of node 4 is negative"),
    ("tubes-nan", "trace {f}/nanpos.npz --rays {f}/R.npz --out {f}/h.npz", 1, "position of node 2 is not finite"),
    ("fit-one-point", "fit {f}/one.csv --tol 0.1 --out {f}/fit.npz", 1, "tube 0 has 1 point"),
    ("study-no-cases", "study roots {f}/c0.npz --json {f}/o.json", 1, "no cases (M = 0)"),
    ("study-negative-radius", "study roots {f}/cneg.npz --json {f}/o.json", 1, "control_radius of case 0 has a negative end radius"),
    ("study-origin-length", "study roots {f}/corigin.npz --json {f}/o.json", 1, "origin must have shape (3, 3) for 3 cases, got (2, 3)"),
    ("study-text", "study roots {f}/text.npz --json {f}/o.json", 1, "not an .npz archive"),
]


def _refused(argv: str, status: int, needle: str, f: Path, capsys) -> str:
    before = _snapshot(f)
    rc = main([a.format(f=f) for a in argv.split()])
    err = capsys.readouterr().err
    assert rc == status, err
    assert needle.format(f=f) in err, err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert _snapshot(f) == before, "files changed"
    return err


@pytest.mark.parametrize("argv,status,needle", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_before_any_work(argv, status, needle, folder, capsys):
    _refused(argv, status, needle, folder, capsys)


@pytest.mark.gl
def test_size_beyond_the_gl_driver(gl, folder, capsys):
    side = gl.default_context().info["GL_MAX_TEXTURE_SIZE"]
    _refused(f"render --size {side + 1} 16", 2, f"exceeds the GL driver's GL_MAX_TEXTURE_SIZE of {side}", folder, capsys)


def test_immutable_output_and_folder(folder, capsys):
    """As root, only the immutable attribute stops a write: both are refused up front."""
    import subprocess

    target, lock = folder / "imm.png", folder / "lock"
    target.write_bytes(b"kept")
    lock.mkdir()
    if subprocess.run(["chattr", "+i", str(target), str(lock)], capture_output=True).returncode:
        pytest.skip("chattr +i is not available here (needs root and a filesystem with attributes)")
    try:
        _refused("render --backend jax --out {f}/imm.png --force", 2, "imm.png cannot be replaced", folder, capsys)
        _refused("trace {f}/T.npz --rays {f}/R.npz --out {f}/lock/h.npz", 2, "cannot write into folder {f}/lock", folder, capsys)
    finally:
        subprocess.run(["chattr", "-i", str(target), str(lock)], check=True)


# ---------------------------------------------------------------- outputs: whole, permissions


def test_render_never_leaves_the_image_without_its_buffers(folder, capsys, monkeypatch):
    def disk_full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io, "save_npz", disk_full)
    before = _snapshot(folder)
    rc = main(["render", "--backend", "jax", "--size", "8", "8", "--out", str(folder / "r.png"), "--buffers", str(folder / "r.npz")])
    err = capsys.readouterr().err
    assert rc == 1 and "No space left on device" in err and err.count("\n") == 1
    assert _snapshot(folder) == before  # no r.png, no temporary files


def test_fit_never_leaves_the_tubes_without_the_report(folder, capsys, monkeypatch):
    from tubejax.commands import fit as fit_command

    def broken(*a, **k):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(fit_command, "_report", broken)
    before = _snapshot(folder)
    rc = main(["fit", str(folder / "P.csv"), "--tol", "0.5", "--no-cache", "--out", str(folder / "fit.npz"), "--report", str(folder / "fit.json")])
    assert rc == 1 and "Input/output error" in capsys.readouterr().err
    assert _snapshot(folder) == before


def test_atomic_group_renames_all_or_none(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    with pytest.raises(RuntimeError):
        with io.atomic_group():
            with io.atomic_write(a, "w") as fh:
                fh.write("a")
            with io.atomic_write(b, "w") as fh:
                raise RuntimeError("failed while writing b")
    assert os.listdir(tmp_path) == []
    with io.atomic_group():
        with io.atomic_write(a, "w") as fh:
            fh.write("a")
        assert not a.exists()  # renamed only when the group ends
        with io.atomic_write(b, "w") as fh:
            fh.write("b")
    assert a.read_text() == "a" and b.read_text() == "b" and sorted(os.listdir(tmp_path)) == ["a.txt", "b.txt"]


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_outputs_get_the_umask_permissions(tmp_path, umask):
    old = os.umask(umask)
    try:
        io.save_npz(tmp_path / "x.npz", {"a": np.zeros(2)})
        with io.atomic_write(tmp_path / "y.txt", "w") as fh:
            fh.write("y")
    finally:
        os.umask(old)
    for name in ("x.npz", "y.txt"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask, name


def test_force_replaces_and_keeps_the_rest(folder, capsys):
    assert main(["render", "--backend", "jax", "--size", "8", "8", "--out", str(folder / "old.png"), "--force"]) == 0
    from PIL import Image

    assert Image.open(folder / "old.png").size == (8, 8)


def test_jpeg_by_extension(folder, capsys):
    out = folder / "x.jpg"
    assert main(["render", "--backend", "jax", "--size", "8", "8", "--out", str(out)]) == 0
    assert out.read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG, not PNG bytes under a .jpg name


# ---------------------------------------------------------------- Ctrl-C


def test_ctrl_c_is_one_line_and_writes_nothing(folder, capsys, monkeypatch):
    import tubejax.render

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tubejax.render, "render_raster", interrupted)
    before = _snapshot(folder)
    assert main(["render", "--backend", "jax", "--out", str(folder / "r.png")]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted; nothing was written" in err
    assert _snapshot(folder) == before


def test_ctrl_c_in_a_study_says_what_was_saved_and_a_resumed_run_what_it_found(folder, capsys, monkeypatch):
    from tubejax.study import _runner

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(_runner, "process_chunk", interrupted)
    run = folder / "run"
    argv = ["study", "roots", "--count", "300", "--chunk", "100", "--distribution", "uniform", "--out", str(run)]
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"0 of 3 chunks saved in {run / 'chunks.jsonl'}; run the same command again to resume" in err
    with open(run / "chunks.jsonl", "a") as fh:  # as if two chunks had been done before
        fh.write(json.dumps({"chunk": 0}) + "\n" + json.dumps({"chunk": 1}) + "\n")
    assert main(argv) == 130
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"resuming {run}: 2 of 3 chunks on file"
    assert err[1].endswith(f"2 of 3 chunks saved in {run / 'chunks.jsonl'}; run the same command again to resume")


# ---------------------------------------------------------------- misses are inf everywhere


def test_misses_are_inf_in_trace_and_its_output(folder, scene, capsys):
    tubes, o, d = scene
    res = trace(o, d, tubes)
    assert (~res.hit).any() and res.hit.any()
    assert np.all(np.isinf(res.distance[~res.hit])) and np.all(np.isfinite(res.distance[res.hit]))
    assert main(["trace", str(folder / "T.npz"), "--rays", str(folder / "R.npz"), "--out", str(folder / "h.npz")]) == 0
    with np.load(folder / "h.npz") as h:
        np.testing.assert_array_equal(h["distance"], res.distance)
        assert np.all(h["segment"][~h["hit"]] == -1)


# ---------------------------------------------------------------- far from the origin

FAR_SHIFT = np.array([1.0e7, -1.0e7, 5.0e6])


@pytest.fixture(scope="module")
def far_scenes():
    """The default scene scaled by 64 with integer node positions, at the origin and moved
    by FAR_SHIFT: both exact in float32 (spacing 1 at 1e7), the same tubes."""
    s = datasets.default_scene()
    p = np.round(np.asarray(s.position, np.float64) * 64)

    def make(shift):
        return Tubes.from_arrays(p + shift, np.asarray(s.radius) * 64, np.asarray(s.tangent) * 64, np.asarray(s.radius_tangent) * 64, np.asarray(s.segments), np.asarray(s.color), np.asarray(s.color_tangent))

    near, far = make(0.0), make(FAR_SHIFT)
    np.testing.assert_array_equal(np.asarray(far.position, np.float64) - FAR_SHIFT, np.asarray(near.position, np.float64))
    return near, far


def _same_image(a, b):
    differ = (a.hit != b.hit) | np.any(np.abs(a.color - b.color) > 2 / 255, axis=-1)
    assert differ.mean() <= 1e-3, differ.mean()
    both = a.hit & b.hit
    assert np.abs(a.depth[both] - b.depth[both]).max() <= 1e-5 * np.abs(a.depth[both]).max()


def test_far_scene_renders_as_at_the_origin_jax(far_scenes):
    from tubejax.render import render_raster

    near, far = far_scenes
    a, b = (render_raster(t, orbit_camera(t, angle=50, width=64, height=48)) for t in (near, far))
    assert a.hit.mean() > 0.2
    _same_image(a, b)


@pytest.mark.gl
def test_far_scene_renders_as_at_the_origin_glsl(gl, far_scenes):
    near, far = far_scenes
    a, b = (gl.render_gl(t, orbit_camera(t, angle=50, width=64, height=48)) for t in (near, far))
    assert a.hit.mean() > 0.2
    _same_image(a, b)
    o_n, d_n = orbit_camera(near, width=12, height=12).rays(np.float64)
    o_f, d_f = orbit_camera(far, width=12, height=12).rays(np.float64)
    g_n, g_f = gl.trace_gl(o_n, d_n, near), gl.trace_gl(o_f, d_f, far)
    assert g_n.hit.sum() > 20 and np.array_equal(g_n.hit, g_f.hit) and np.array_equal(g_n.segment, g_f.segment)


def test_far_scene_traces_as_at_the_origin(far_scenes):
    near, far = far_scenes
    o_n, d_n = orbit_camera(near, width=12, height=12).rays(np.float64)
    o_f, d_f = orbit_camera(far, width=12, height=12).rays(np.float64)
    np.testing.assert_allclose(o_f - FAR_SHIFT, o_n, atol=1e-6)
    r_n, r_f = trace(o_n, d_n, near), trace(o_f, d_f, far)
    assert r_n.hit.sum() > 20
    np.testing.assert_array_equal(r_n.hit, r_f.hit)
    np.testing.assert_array_equal(r_n.segment, r_f.segment)
    h = r_n.hit
    np.testing.assert_allclose(r_f.distance[h], r_n.distance[h], rtol=1e-5)
    np.testing.assert_allclose(r_f.t[h], r_n.t[h], atol=2.0**-CUBIC_ITERATIONS)  # the final bracket


def test_radius_below_float32_resolution_is_named():
    p = np.array([[0.0, 0.0, 0.0], [1.0e6, 0.0, 0.0], [2.0e6, 0.0, 0.0]])
    tubes = Tubes.from_arrays(p, np.array([1.0, 0.01, 1.0]), np.tile([1.0e6, 0.0, 0.0], (3, 1)))
    # The warning comes before any work: here the ray is refused right after it.
    with pytest.warns(UserWarning, match=r"radius of node 1 \(0.01\) is below the float32 spacing"):
        with pytest.raises(ValueError, match="origin of ray 0 is not finite"):
            trace(np.array([[np.nan, -5.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), tubes)


# ---------------------------------------------------------------- held-out sweep

#: A wider sweep, kept out of the default suite: (argv, exit status, text of the message).
HELD_OUT = [
    ("render --backend jax --fov inf", 2, "--fov"), ("render --backend jax --angle inf", 2, "--angle"),
    ("render --backend jax --elevation nan", 2, "--elevation"), ("render --backend jax --size 0 0", 2, "--size"),
    ("render --backend jax --size -1 5", 2, "--size"), ("render --backend jax --size 1.5 2", 2, "--size"),
    ("render --backend jax --size 20000 20000", 2, "--size"), ("render --backend jax --iterations -3", 2, "--iterations"),
    ("render --backend jax --iterations 1e9", 2, "--iterations"), ("render --backend jax --iterations nan", 2, "--iterations"),
    ("render --backend jax --adaptive -1", 2, "--adaptive"), ("render --backend jax --adaptive nan", 2, "--adaptive"),
    ("render --backend jax --adaptive 0.5 --method sphere_tracing", 2, "--adaptive"), ("render --method bogus", 2, "--method"),
    ("render --backend vulkan", 2, "--backend"), ("render --view medium", 2, "--view"), ("render --backend jax --out {f}/x.gif", 2, "--out"),
    ("render --backend jax --out {f}/noext", 2, "--out"), ("render --backend jax --out {f}/T.npz", 2, "--out"),
    ("render --backend jax --out {f}/x.png --buffers {f}/x.png", 2, "--buffers"), ("render {f}/T.npz --backend jax --out {f}/x.png --buffers {f}/T.npz", 2, "is also the input"),
    ("render --backend jax --out {f}/sub", 2, "is a folder"), ("render {f}/empty.npz --backend jax", 1, "empty file"),
    ("render {f}/text.npz --backend jax", 1, "not an .npz archive"), ("render {f}/nanpos.npz --backend jax", 1, "position of node 2"),
    ("render {f}/lone.npz --backend jax", 1, "single .npy"), ("render {f}/objects.npz --backend jax", 1, "object arrays"),
    ("render {f}/P.csv/x.npz --backend jax", 2, "no such tube file"), ("render {f}/one.csv --backend jax", 1, "tube 0 has 1 point"),
    ("render {f}/T.npz {f}/R.npz", 2, "unrecognized arguments"), ("render --backend jax --size 8", 2, "--size"),
    ("trace --rays {f}/R.npz --out {f}/h.npz", 2, "TUBES"), ("trace {f}/T.npz --tubes {f}/T.npz --rays {f}/R.npz --out {f}/h.npz", 2, "once"),
    ("trace {f}/T.npz --out {f}/h.npz", 2, "--rays"), ("trace {f}/T.npz --rays {f}/R.npz", 2, "--out"),
    ("trace {f}/T.npz --rays {f}/sub --out {f}/h.npz", 2, "is a folder"), ("trace {f}/T.npz --rays {f}/P.csv --out {f}/h.npz", 2, "--rays"),
    ("trace {f}/T.npz --rays {f}/R.npz --out {f}/h.npz --near inf", 2, "--near"), ("trace {f}/T.npz --rays {f}/R.npz --out {f}/old.npz", 2, "exists"),
    ("trace {f}/T.npz --rays {f}/R.npz --out {f}/T.npz", 2, "is also the input TUBES"), ("trace {f}/T.npz --rays {f}/R.npz --out {f}/h.csv", 2, "--out"),
    ("trace {f}/T.npz --rays {f}/R.npz --out {f}/h.npz --iterations 0", 2, "--iterations"), ("trace {f}/T.npz --rays {f}/R.npz --out {f}/h.npz --method x", 2, "--method"),
    ("trace {f}/T.npz --rays {f}/R.npz --out {f}/h.npz --backend cuda", 2, "--backend"), ("trace {f}/T.npz --rays {f}/trunc.npz --out {f}/h.npz", 1, "truncated"),
    ("trace {f}/T.npz --rays {f}/T.npz --out {f}/h.npz", 1, "missing key(s) origin, direction"), ("trace {f}/T.npz --rays {f}/mismatch.npz --out {f}/h.npz", 1, "origin has 16 rays, direction 15"),
    ("trace {f}/negr.npz --rays {f}/R.npz --out {f}/h.npz", 1, "radius of node 4"), ("trace {f}/missing.csv --rays {f}/R.npz --out {f}/h.npz", 2, "no such tube file"),
    ("trace {f}/T.npz --rays {f}/R.npz --out /proc/h.npz", 2, "cannot write"), ("trace {f}/T.npz --rays {f}/R.npz --out {f}/readonly.png", 2, "--out"),
    ("fit {f}/missing.csv --tol 0.1 --out {f}/fit.npz", 2, "no such polyline file"), ("fit {f}/P.csv --tol 0 --out {f}/fit.npz", 2, "--tol"),
    ("fit {f}/P.csv --tol -1 --out {f}/fit.npz", 2, "--tol"), ("fit {f}/P.csv --tol inf --out {f}/fit.npz", 2, "--tol"),
    ("fit {f}/P.csv --tol 0.1 --out {f}/fit.png", 2, "--out"), ("fit {f}/P.csv --tol 0.1 --out {f}/old.npz", 2, "exists"),
    ("fit {f}/P.csv --tol 0.1 --out {f}/fit.npz --report {f}/r.txt", 2, "--report"), ("fit {f}/T.npz --tol 0.1 --out {f}/T.npz", 2, "is also the input"),
    ("fit {f}/P.csv --tol 0.1 --out {f}/fit.npz --report {f}/sub", 2, "is a folder"), ("fit {f}/scene.vtk --tol 0.1 --out {f}/fit.npz", 2, ".vtk"),
    ("fit {f}/empty.npz --tol 0.1 --out {f}/fit.npz", 1, "empty file"), ("fit {f}/text.npz --tol 0.1 --out {f}/fit.npz", 1, "not an .npz"),
    ("fit {f}/P.csv --out {f}/fit.npz", 2, "--tol"), ("fit {f}/P.csv --tol 0.1", 2, "--out"),
    ("study roots --count -5 --out {f}/run", 2, "--count"), ("study roots --count nan --out {f}/run", 2, "--count"),
    ("study roots --max-chunks 0 --out {f}/run", 2, "--max-chunks"), ("study roots --seed -1 --out {f}/run", 2, "--seed"),
    ("study roots --seed 1.5 --out {f}/run", 2, "--seed"), ("study roots --distribution bogus --out {f}/run", 2, "--distribution"),
    ("study roots --distribution , --out {f}/run", 2, "--distribution"), ("study roots", 2, "--out DIR"),
    ("study roots {f}/C.npz", 2, "--json"), ("study roots {f}/C.npz --json {f}/o.txt", 2, "--json"),
    ("study roots {f}/C.npz --cases {f}/C.npz --json {f}/o.json", 2, "once"), ("study roots {f}/nodir.npz --json {f}/o.json", 1, "missing key(s)"),
    ("study roots {f}/trunc.npz --json {f}/o.json", 1, "truncated"), ("study roots {f}/missing.npz --json {f}/o.json", 2, "no such case file"),
    ("study roots {f}/P.csv --json {f}/o.json", 2, "CASES"), ("study bogus", 2, "invalid choice"),
    ("study roots --out /proc/run", 2, "cannot write"), ("study roots --out {f}/P.csv/run", 2, "is a file"),
    ("bench trace --segments 0", 2, "--segments"), ("bench render --jax-frames -1", 2, "--jax-frames"),
    ("bench fit --tol 0", 2, "--tol"), ("bench render --method foo", 2, "--method"), ("bench render --method ,", 2, "--method"),
    ("bench nope", 2, "invalid choice"), ("bench trace --pairs 5", 2, "not an option of bench trace"),
    ("bench fit --points 1.5", 2, "--points"), ("bench intersect --pairs 1e30", 2, "--pairs"), ("bench render --adaptive 0", 2, "--adaptive"),
    ("view --size 0 0", 2, "--size"), ("view --size 100000 10", 2, "--size"), ("view --snapshot {f}/x.gif --frames 1", 2, "--snapshot"),
    ("view --snapshot {f}/x.png", 2, "needs --frames"), ("view --keys xyz", 2, "--keys"), ("view --method bogus", 2, "--method"),
    ("view --iterations 0", 2, "--iterations"), ("view {f}/missing.npz", 2, "no such tube file"),
    ("view --snapshot {f}/old.png --frames 1", 2, "exists"), ("view {f}/negr.npz --frames 1", 1, "radius of node 4"),
    ("nonsense", 2, "invalid choice"), ("render --bogus-option", 2, "unrecognized arguments"),
]


@pytest.mark.slow
@pytest.mark.parametrize("argv,status,needle", HELD_OUT, ids=[c[0] for c in HELD_OUT])
def test_held_out_bad_inputs(argv, status, needle, folder, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)  # a view that got past its checks fails on the window, not hangs
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    _refused(argv, status, needle, folder, capsys)
