"""Streaming fits of files (chunks, manifest, resume), noise estimate and smoothing, the DIPY
baseline and the synthetic tractogram generator; accuracy checked by the independent dense
float64 check of test_fit."""

import json
import warnings

import numpy as np
import pytest

from tubejax import Polylines, cli, flows, io
from tubejax import fit as F
from tubejax.fit import _stream

from test_fit import assert_within, honest_chains


@pytest.fixture(scope="module")
def small_trk(tmp_path_factory):
    path = tmp_path_factory.mktemp("trk") / "syn.trk"
    n = flows.write_tractogram(path, 30, chunk=8, seed=2)
    return path, n


def test_generator_is_deterministic_per_chunk_and_counts_match(small_trk):
    path, n = small_trk
    a = flows.tractogram_chunk(1, 8, seed=2)
    b = flows.tractogram_chunk(1, 8, seed=2)
    assert all(np.array_equal(p, q) for p, q in zip(a.points, b.points))
    assert not np.array_equal(flows.tractogram_chunk(2, 8, seed=2).points[0], a.points[0])
    # The written file holds the chunks in order, as float32.
    chunks = list(flows.tractogram_chunks(30, chunk=8, seed=2))
    assert sum(len(c) for c in chunks) == 30 and sum(c.num_points for c in chunks) == n
    assert _stream.count_points(path) == (30, n)
    loaded = io.load_polylines(path)
    np.testing.assert_allclose(loaded.points[9], chunks[1].points[1], rtol=0, atol=1e-5)  # float32 in the file
    steps = np.concatenate([np.linalg.norm(np.diff(p, axis=0), axis=1) for p in loaded.points])
    assert 1.7 < steps.mean() < 2.4  # 2 mm steps (plus the cross-section's twist and the noise)


def test_file_in_chunks_equals_fit_in_memory(small_trk, tmp_path):
    path, _ = small_trk
    out = tmp_path / "fit.npz"
    totals = _stream.fit_file(path, out, 0.25, chunk=7, progress=False)
    assert totals.within_tolerance and totals.chunks == 5 and not (tmp_path / "fit.npz.parts").exists()
    pl = io.load_polylines(path)
    whole = F.fit(pl, 0.25)
    # Tubes are fitted independently: chunking changes nothing.
    assert totals.nodes == whole.num_nodes and totals.input_points == pl.num_points
    tubes = io.load(out)
    assert tubes.num_nodes == whole.num_nodes
    # Without a radius in the file, every chunk has the first chunk's default radius.
    r0 = next(_stream.read_chunks(path, 7)).default_radius()
    pl = Polylines(pl.points, tuple(np.full(len(p), r0) for p in pl.points))
    m = F.measure(tubes, pl, 0.25)
    assert m.within_tolerance, m.summary()
    assert_within(m, pl, F.tolerances(pl, 0.25))
    honest_chains(m)


def test_interrupted_run_resumes_and_refuses_other_settings(small_trk, tmp_path):
    path, _ = small_trk
    out, work = tmp_path / "fit.npz", tmp_path / "work"
    first = _stream.fit_file(path, out, 0.25, chunk=8, work=work, progress=False, max_chunks=2)
    assert not first.info["complete"] and not out.exists()
    man = json.loads((work / _stream.MANIFEST).read_text())
    assert sorted(man["chunks"]) == ["0", "1"]
    with pytest.raises(ValueError, match="other settings"):
        _stream.fit_file(path, out, 0.5, chunk=8, work=work, progress=False)
    rest = _stream.fit_file(path, out, 0.25, chunk=8, work=work, progress=False, keep_work=True)
    assert rest.info["complete"] and out.exists() and rest.chunks == 4
    ref = _stream.fit_file(path, tmp_path / "ref.npz", 0.25, chunk=8, progress=False)
    assert rest.nodes == ref.nodes and rest.input_points == ref.input_points
    a, b = io.load(out), io.load(tmp_path / "ref.npz")
    np.testing.assert_array_equal(np.asarray(a.position), np.asarray(b.position))


def test_parallel_workers_give_the_same_file_and_records(small_trk, tmp_path):
    # Chunks fitted by two worker processes land in chunk order: the same output bytes and
    # manifest records (but for the seconds) as one process.
    path, _ = small_trk
    outs, records = [], []
    for w in (1, 2):
        out, work = tmp_path / f"fit_{w}.npz", tmp_path / f"work_{w}"
        totals = _stream.fit_file(path, out, 0.25, chunk=7, work=work, progress=False, keep_work=True, workers=w)
        assert totals.within_tolerance and totals.chunks == 5 and totals.info["workers"] == w
        outs.append(out.read_bytes())
        man = json.loads((work / _stream.MANIFEST).read_text())
        records.append({k: {f: v for f, v in row.items() if f != "seconds"} for k, row in man["chunks"].items()})
    assert outs[0] == outs[1] and records[0] == records[1]
    assert totals.info["peak_rss_mib_workers"] > 0  # the workers' own peaks are counted


def test_cli_streams_trk_with_report(small_trk, tmp_path, capsys):
    path, n = small_trk
    out, rep = tmp_path / "o.npz", tmp_path / "r.json"
    assert cli.main(["fit", str(path), "--tol", "0.25", "--out", str(out), "--report", str(rep), "--chunk", "10", "--workers", "1", "--no-cache", "--progress", "off"]) == 0
    line = capsys.readouterr().out
    assert "all points within tolerance" in line and "peak memory" in line and "points/s" in line
    r = json.loads(rep.read_text())
    assert r["input_points"] == n and r["points_above_tolerance"] == 0 and r["chunks"] == 3 and r["peak_rss_mib"] > 0


def test_cli_fit_errors(tmp_path, capsys):
    bad = tmp_path / "bad.trk"
    bad.write_bytes(b"not a trackvis file" * 10)
    assert cli.main(["fit", str(bad), "--tol", "0.1", "--out", str(tmp_path / "o.npz"), "--no-cache"]) == 1
    assert "unreadable" in capsys.readouterr().err
    # a missing input is a usage error (exit 2), caught before any work
    assert cli.main(["fit", str(tmp_path / "missing.tck"), "--tol", "0.1", "--out", str(tmp_path / "o.npz"), "--no-cache"]) == 2
    assert "no such polyline file" in capsys.readouterr().err


def test_noise_estimate_is_robust_and_close():
    rng = np.random.default_rng(4)
    s = np.linspace(0, 6, 400)
    curve = np.stack([10 * np.cos(s), 10 * np.sin(s), 2 * s], axis=1)  # radius of curvature ~10, step ~0.16
    for sigma in (0.0, 0.02, 0.1):
        noisy = curve + rng.normal(0, sigma, curve.shape)
        noisy[::50] += 3.0  # a few outliers: the median ignores them
        est = F.noise_sigma(Polylines([noisy, noisy[:4]]))
        assert est[1] == 0.0  # too short to tell
        if sigma:
            assert abs(est[0] / sigma - 1) < 0.15, (sigma, est[0])
        else:
            assert est[0] < 0.01


def test_noisy_input_warns_and_smoothing_fits_the_smoothed_points():
    clean = flows.tractography(6, 600, noise=0.0, seed=5)
    noisy = flows.tractography(6, 600, noise=0.05, seed=5)
    with pytest.warns(F.NoiseWarning, match="estimated noise"):
        raw = F.fit(noisy, 0.1)
    assert raw.within_tolerance and raw.info["noisy_tubes"] == 6
    with warnings.catch_warnings():
        warnings.simplefilter("error", F.NoiseWarning)
        sm = F.fit(noisy, 0.1, smooth=True)
        F.fit(clean, 0.1)  # clean input: no warning
    assert sm.info["smoothed"] and sm.within_tolerance
    smoothed, lam = F.smooth(noisy)
    assert np.all(lam > 0)
    # The tolerance holds for the smoothed points (independent check), which stay within the
    # noise of the input (RMS per coordinate at most the estimate).
    assert_within(sm, smoothed, F.tolerances(smoothed, 0.1))
    sigma = F.noise_sigma(noisy)
    for p, q, s_ in zip(noisy.points, smoothed.points, sigma):
        assert np.sqrt(np.mean((p - q) ** 2)) <= s_ + 1e-12
    assert sm.num_nodes < 0.5 * raw.num_nodes
    assert sm.info["raw_max_distance"] > 0.1  # the raw points are farther: that is the smoothing


def test_dipy_baseline_meets_the_tolerance():
    pytest.importorskip("dipy")
    pl = flows.tractogram_chunk(0, 20, seed=1)
    d = F.dipy_compress(pl, 0.25)
    assert d.within_tolerance, d.summary()
    assert_within(d, pl, F.tolerances(pl, 0.25))
    fitted = F.fit(pl, 0.25)
    assert fitted.num_nodes < d.num_nodes
