"""One command-line convention (issue 13, item 6): positional inputs, formats and defaults in
`--help`, `--version`, one bench parser, progress on stderr."""

import numpy as np
import pytest

from tubejax import __version__, datasets, io, orbit_camera, save
from tubejax.cli import COMMANDS, main


def _help(capsys, *argv) -> str:
    assert main([*argv, "--help"]) == 0
    return capsys.readouterr().out


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"tubejax {__version__}"


@pytest.mark.parametrize("command", COMMANDS)
def test_help_lists_formats_and_defaults(command, capsys):
    text = " ".join(_help(capsys, *(["study", "roots"] if command == "study" else [command])).split())
    assert "--debug" in text
    if command in ("render", "view", "trace"):
        assert "TUBES" in text and "[" + ", ".join(io.LOADERS) + "]" in text  # positional input, its formats
        assert "(default: cubic)" in text
    if command == "render":
        assert "[" + ", ".join(io.IMAGE_FORMATS) + "]" in text and "(default: tubejax_render.png)" in text
        assert "(default: 512 512)" in text and "(default: glsl)" in text
    if command == "fit":
        assert "INPUT" in text and "[" + ", ".join(io.POLYLINE_LOADERS) + "]" in text and "[" + ", ".join(io.SAVERS) + "]" in text
    if command == "study":
        assert "CASES" in text and "(default: 65536)" in text
    if command == "bench":
        assert "intersect: (ray, sub-segment) pairs; default: 200000" in text


def test_viewer_help_names_the_default_method(capsys):
    text = " ".join(_help(capsys, "view").split())
    assert "bisection iteration" not in text and "default method, cubic" in text


def test_trace_takes_the_tubes_positionally_and_as_the_old_option(tmp_path, capsys):
    tubes = datasets.helix(n_segments=8, radius=0.2)
    save(tmp_path / "T.npz", tubes)
    o, d = orbit_camera(tubes, width=4, height=4).rays()
    np.savez(tmp_path / "R.npz", origin=o, direction=d)
    for k, argv in enumerate(([str(tmp_path / "T.npz")], ["--tubes", str(tmp_path / "T.npz")])):
        assert main(["trace", *argv, "--rays", str(tmp_path / "R.npz"), "--out", str(tmp_path / f"h{k}.npz")]) == 0
    with np.load(tmp_path / "h0.npz") as a, np.load(tmp_path / "h1.npz") as b:
        np.testing.assert_array_equal(a["distance"], b["distance"])


def test_python_m_bench_is_the_same_command_line(capsys):
    from tubejax import bench

    assert bench.main(["intersect", "--rays", "5"]) == 2
    assert "tubejax bench: error: argument --rays: not an option of bench intersect (it takes --pairs)" in capsys.readouterr().err
    assert bench.main(["render", "--jax-frames", "-1"]) == 2


def test_every_benchmark_option_is_declared():
    from tubejax.bench import BENCHES
    from tubejax.commands.bench import OPTIONS

    for name, b in BENCHES.items():
        assert set(b.options) <= set(OPTIONS), name


def test_progress_line_on_stderr(tmp_path, capsys):
    """`--progress on` ticks on stderr while the frame renders; the result line stays on stdout."""
    assert main(["render", "--backend", "jax", "--size", "8", "8", "--out", str(tmp_path / "p.png"), "--progress", "on"]) == 0
    out, err = capsys.readouterr()
    assert "render (jax, 8x8, 192 segments):" in err and out.startswith("wrote ")
