"""Command-line help, the main job, and the procedural datasets."""

import subprocess
import sys

import numpy as np
import pytest

from tubejax import datasets
from tubejax.cli import COMMANDS
from tubejax.datasets import BUNDLE_SIZE, FURBALL_SIZE, _split_counts


def run_cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "tubejax", *args], capture_output=True, text=True, timeout=600, **kw)


def test_help_on_every_subcommand(capsys):
    """`python -m tubejax --help` lists every command (the entry point, in a process of its
    own); each command's own help, through the same `main` in this process (a process per
    command costs a JAX import each)."""
    from tubejax.cli import main

    p = run_cli("--help")
    assert p.returncode == 0
    for name in COMMANDS:
        assert name in p.stdout
        capsys.readouterr()
        assert main([name, "--help"]) == 0
        out = capsys.readouterr().out
        assert "usage: tubejax " + name in out, (name, out[:300])


def test_render_main_job_writes_png(tmp_path):
    from PIL import Image

    out = tmp_path / "r.png"
    p = run_cli("render", "--backend", "jax", "--size", "48", "40", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert str(out) in p.stdout
    img = np.asarray(Image.open(out))
    assert img.shape == (40, 48, 3)
    assert (img < 250).any(axis=2).mean() > 0.1  # tubes cover part of the view


def test_dataset_sizes_small_and_full_counts():
    h = datasets.helix(n_segments=10)
    assert h.num_segments == 10 and h.num_nodes == 11
    f = datasets.furball(n_tubes=6, n_segments=40, seed=1)
    assert f.num_segments == 40
    b = datasets.bundle(n_tubes=5, n_segments=60, seed=2)
    assert b.num_segments == 60 and b.num_nodes == 65
    rng = np.random.default_rng(0)
    for tubes, segs in (FURBALL_SIZE, BUNDLE_SIZE):
        c = _split_counts(segs, tubes, rng)
        assert c.sum() == segs and c.min() >= 1 and len(c) == tubes


def test_bundle_full_size():
    b = datasets.bundle(*BUNDLE_SIZE)
    assert b.num_segments == 105_640 and b.num_nodes == 105_640 + 1_250


def test_seeds_reproduce():
    a, b = datasets.furball(n_tubes=3, seed=5), datasets.furball(n_tubes=3, seed=5)
    np.testing.assert_array_equal(np.asarray(a.position), np.asarray(b.position))
    c = datasets.furball(n_tubes=3, seed=6)
    assert not np.array_equal(np.asarray(a.position), np.asarray(c.position))


@pytest.mark.slow
def test_furball_full_size():
    f = datasets.furball(*FURBALL_SIZE)
    assert f.num_segments == 787_327 and f.num_nodes == 787_327 + 10_000
