"""Fitting a polyline file chunk by chunk: bounded memory, resumable, with progress.

`fit_file(input, output, tol, work=...)`:

1. **Read lazily**: `.trk` / `.tck` through nibabel's lazy loading (`lazy_load=True`), one
   chunk of `chunk` streamlines at a time; other formats (`.csv`, `.npz`, `.bezdat`) are
   read whole and cut into the same chunks. Memory is that of one chunk and its fit (plus
   the fitted output, which is a fraction of the input).
2. **Fit** each chunk (`_reduce.fit_chunk`, every point measured) and write its tubes and
   counts to `work/chunk_NNNNNN.npz`, then record it in `work/manifest.json` (both writes
   atomic). The manifest holds the settings and the input's size and modification time: a
   run restarted with the same settings skips the chunks on record (it still reads past
   their streamlines), one with other settings is refused (`ValueError`).
3. **Join** the chunk files into `output` (node indices offset, chunk order; any format of
   `tubejax.save`, in the input's space with its `Header`; a `.trk` / `.tck` resampled at
   the input's mean point spacing unless `save_options` say otherwise) and return the
   totals (`Totals`): counts, errors (per scalar too), time, peak resident memory. The work
   folder is removed after the output is written, unless `keep_work`.

The progress bar counts input points (tqdm), with the running reduction (points per node)
and the worst error so far as a fraction of the tolerance. Colours from a per-point
`value` are normalised over the first chunk's value range, and polylines without a radius
get the first chunk's default radius (`Polylines.default_radius`) throughout: a lazily
read file's ranges are not known before the end.
"""

from __future__ import annotations

import dataclasses
import json
import os
import resource
import shutil
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from .._model import Tubes
from .._polylines import Polylines
from ._noise import noise_sigma
from ._noise import smooth as smooth_polylines
from ._reduce import NOISY_FRACTION, NoiseWarning, check_noise, fit_chunk, noise_message, tolerances
from ._result import Reduction
from ._select import FitConfig

MANIFEST = "manifest.json"
#: Streamlines per chunk by default (a whole-brain tractogram of 1e6 streamlines: 100 chunks).
CHUNK = 10_000
STREAMING_SUFFIXES = (".trk", ".tck")


def count_points(path) -> tuple[int | None, int | None]:
    """(streamlines, points) of a `.trk` / `.tck` file from its header and size, without
    reading the data (None where not known)."""
    try:
        return _count_points(Path(path))
    except Exception:  # unreadable header: the reading itself reports it
        return None, None


def _count_points(path: Path):
    import nibabel as nib

    size = path.stat().st_size
    if path.suffix.lower() == ".trk":
        hdr = nib.streamlines.TrkFile._read_header(str(path))
        n = int(hdr["nb_streamlines"])
        per_point = 4 * (3 + int(hdr["nb_scalars_per_point"]))
        data = size - 1000 - n * 4 * (1 + int(hdr["nb_properties_per_streamline"]))
        return n, data // per_point
    if path.suffix.lower() == ".tck":
        hdr = nib.streamlines.TckFile._read_header(str(path))
        n = int(hdr.get("count", 0)) or None
        rows = (size - int(hdr["_offset_data"])) // 12
        return n, (rows - (n or 0) - 1) if n else None
    return None, None


def read_chunks(path, chunk: int = CHUNK) -> Iterator[Polylines]:
    """Polylines of `path`, `chunk` streamlines at a time (lazily for `.trk` / `.tck`)."""
    path = Path(path)
    if path.suffix.lower() not in STREAMING_SUFFIXES:
        from ..io import load_polylines

        pl = load_polylines(path)
        for first in range(0, len(pl), chunk):
            yield pl.subset(range(first, min(first + chunk, len(pl))))
        return
    from ..io import iter_streamlines

    yield from iter_streamlines(path, chunk, lazy=True)


@dataclass
class Totals:
    """Counts and errors of a whole file, summed over its chunks."""

    tubes: int = 0
    input_points: int = 0
    nodes: int = 0
    segments: int = 0
    max_distance: float = 0.0
    sum_sq_distance: float = 0.0
    max_radius_error: float = 0.0
    max_ratio: float = 0.0
    points_above: int = 0
    tubes_above: int = 0
    fallback_tubes: int = 0
    noisy_tubes: int = 0
    seconds: float = 0.0
    chunks: int = 0
    value_max_error: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def add(self, row: dict) -> None:
        for name, e in row.get("value_max_error", {}).items():
            self.value_max_error[name] = max(self.value_max_error.get(name, 0.0), float(e))
        for k in ("tubes", "input_points", "nodes", "segments", "points_above", "tubes_above", "fallback_tubes", "noisy_tubes"):
            setattr(self, k, getattr(self, k) + int(row[k]))
        for k in ("max_distance", "max_radius_error", "max_ratio"):
            setattr(self, k, max(getattr(self, k), float(row[k])))
        self.sum_sq_distance += float(row["sum_sq_distance"])
        self.seconds += float(row["seconds"])
        self.chunks += 1

    @property
    def rms_distance(self) -> float:
        return float(np.sqrt(self.sum_sq_distance / max(self.input_points, 1)))

    @property
    def within_tolerance(self) -> bool:
        return self.points_above == 0

    def summary(self) -> str:
        s = (
            f"fit: {self.tubes} tubes, {self.input_points} points -> {self.nodes} nodes / {self.segments} segments "
            f"({self.input_points / max(self.nodes, 1):.1f}x fewer nodes); distance max {self.max_distance:.4g} rms {self.rms_distance:.4g}, "
            f"radius error max {self.max_radius_error:.4g}; max error/tolerance {self.max_ratio:.3f}; {self.seconds:.2f} s fitting"
        )
        if self.value_max_error:
            s += "; scalar error max " + ", ".join(f"{n} {e:.3g}" for n, e in self.value_max_error.items())
        if self.within_tolerance:
            return s + "; all points within tolerance"
        return s + f"; WARNING: {self.points_above} points in {self.tubes_above} tubes ABOVE tolerance"


def chunk_row(r: Reduction, seconds: float, noisy: int) -> dict:
    """The per-chunk record of the manifest."""
    d = np.concatenate(r.distance)
    return dict(
        tubes=len(r.distance),
        input_points=r.input_points,
        nodes=r.num_nodes,
        segments=r.num_segments,
        max_distance=r.max_distance,
        sum_sq_distance=float(np.sum(d * d)),
        max_radius_error=r.max_radius_error,
        max_ratio=float(r.ratio.max()),
        points_above=r.points_above,
        tubes_above=r.tubes_above,
        fallback_tubes=int(r.info.get("fallback_tubes", 0)),
        noisy_tubes=int(noisy),
        seconds=seconds,
        value_max_error=dict(r.info.get("value_max_error", {})),
    )


def _settings(input_path: Path, tol, relative, smooth, prune, chunk, config: FitConfig) -> dict:
    st = input_path.stat()
    settings = dict(input=str(input_path.resolve()), size=st.st_size, mtime_ns=st.st_mtime_ns, tol=float(tol), relative=bool(relative), smooth=bool(smooth), prune=bool(prune), chunk=int(chunk), config=asdict(config))
    return json.loads(json.dumps(settings))  # as the manifest holds them (tuples become lists)


def _write_json(path: Path, obj) -> None:
    from ..io import atomic_write

    with atomic_write(path, "w") as fh:
        json.dump(obj, fh, indent=1)
        fh.flush()
        os.fsync(fh.fileno())


def _open_work(work: Path, settings: dict) -> dict:
    """Create or reopen the work folder; returns the chunk records already done."""
    work.mkdir(parents=True, exist_ok=True)
    man = work / MANIFEST
    if man.exists():
        old = json.loads(man.read_text())
        if old.get("settings") != settings:
            raise ValueError(f"{work}: holds a run with other settings or another input ({man}); use another --work folder or delete it")
        return {int(k): v for k, v in old.get("chunks", {}).items() if (work / _chunk_name(int(k))).exists()}
    _write_json(man, dict(settings=settings, chunks={}))
    return {}


def _chunk_name(i: int) -> str:
    return f"chunk_{i:06d}.npz"


def _save_chunk(path: Path, r: Reduction) -> None:
    from ..io import save_tubes_npz

    save_tubes_npz(path, r.tubes)


def join_chunks(work: Path, n_chunks: int, dtype=np.float32) -> Tubes:
    """The tubes of chunk files 0 .. n_chunks - 1, in order, as one set."""
    from .._model import concatenate
    from ..io import load_npz

    return concatenate([load_npz(work / _chunk_name(i), dtype=dtype) for i in range(n_chunks)])


def peak_rss_mib() -> float:
    """Peak resident memory of this process (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def fit_file(
    input_path,
    output_path,
    tol: float,
    *,
    work=None,
    relative: bool = False,
    smooth: bool = False,
    prune: bool = True,
    chunk: int = CHUNK,
    config: FitConfig = FitConfig(),
    progress: bool = True,
    keep_work: bool = False,
    max_chunks: int | None = None,
    workers: int = 1,
    save_options: dict | None = None,
    on_output=None,
) -> Totals:
    """Fit `input_path` chunk by chunk into `output_path` (module docstring). `max_chunks`
    stops after that many new chunks (the run stays resumable; no output is written then).
    `workers`: processes fitting chunks in parallel (`spawn`ed, so a script calling this
    with `workers > 1` needs the `if __name__ == "__main__":` guard); 1 (the default) fits
    in this process. The output does not depend on it.
    `save_options` go to `tubejax.save` (`step`, `chord_error`); a `.trk` / `.tck` output
    without either is resampled at the input's mean point spacing. `on_output(totals)` runs
    with the output's write in one `io.atomic_group`, so what it writes (e.g. a report)
    lands together with the output, or neither does."""
    from ..io import SAVERS

    input_path, output_path = Path(input_path), Path(output_path)
    if output_path.suffix.lower() not in SAVERS:
        raise ValueError(f"cannot write {output_path}: tube formats are {', '.join(sorted(SAVERS))}")
    if not np.isfinite(tol) or tol < 0:
        raise ValueError(f"tolerance must be finite and >= 0, got {tol}")
    if chunk < 1:
        raise ValueError(f"chunk must be at least 1 streamline, got {chunk}")
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if not input_path.exists():
        raise FileNotFoundError(f"no such file: {input_path}")
    work = Path(work) if work is not None else output_path.with_name(output_path.name + ".parts")
    settings = _settings(input_path, tol, relative, smooth, prune, chunk, config)
    _, total_points = count_points(input_path)
    fresh = not (work / MANIFEST).exists()
    done = _open_work(work, settings)
    try:
        return _run(
            input_path, output_path, tol, work, done, total_points,
            relative=relative, smooth=smooth, prune=prune, chunk=chunk, config=config, progress=progress, keep_work=keep_work, max_chunks=max_chunks,
            workers=int(workers), save_options=save_options, on_output=on_output,
        )
    except KeyboardInterrupt:
        if fresh and not any(work.glob("chunk_*.npz")):  # nothing worth resuming
            shutil.rmtree(work, ignore_errors=True)
        raise
    except BaseException:
        # An error (not an interruption) leaves nothing behind that this run made: the next run starts afresh.
        if fresh:
            shutil.rmtree(work, ignore_errors=True)
        raise


def fit_chunk_file(pl: Polylines, path: Path, *, tol, relative, smooth, prune, config, value_range) -> tuple[dict, str | None, float]:
    """Fit one chunk and write it to `path` (atomic): its manifest row, the noise warning's
    text (or None) and this process's peak memory (MiB). Runs in a worker process."""
    t0 = time.perf_counter()
    taus = tolerances(pl, tol, relative)
    sigma = noise_sigma(pl)
    noisy = check_noise(taus, sigma, smooth, warn=False)
    message = noise_message(noisy, taus, sigma) if noisy.mean() >= NOISY_FRACTION and not smooth else None
    fit_input = smooth_polylines(pl, sigma)[0] if smooth else pl
    r = fit_chunk(fit_input, taus, prune=prune, config=config, value_range=value_range)
    row = chunk_row(r, time.perf_counter() - t0, int(noisy.sum()))
    _save_chunk(path, r)
    return row, message, peak_rss_mib()


def default_workers() -> int:
    """Worker processes by default: the CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _run(input_path, output_path, tol, work, done, total_points, *, relative, smooth, prune, chunk, config, progress, keep_work, max_chunks, workers, save_options=None, on_output=None) -> Totals:
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor

    from tqdm.auto import tqdm

    from ..io import atomic_group, save

    totals = Totals()
    for i in sorted(done):
        totals.add(done[i])
    bar = tqdm(total=total_points, initial=totals.input_points, unit="pt", unit_scale=True, desc="fit", disable=not progress)
    value_range = None
    new = 0
    n_chunks = 0
    stopped = warned = False
    radius = None
    pool = held = None
    pending = deque()  # (chunk index, future), in chunk order
    worker_peak = {}  # peak memory of each process that fitted chunks

    def record(i: int, result) -> None:
        nonlocal warned
        row, message, peak = result
        worker_peak[peak[1]] = max(worker_peak.get(peak[1], 0.0), peak[0])
        if message is not None and not warned:
            warnings.warn(f"{input_path} (chunk {i}): " + message, NoiseWarning, stacklevel=4)
            warned = True
        done[i] = row
        man = json.loads((work / MANIFEST).read_text())
        man["chunks"][str(i)] = row
        _write_json(work / MANIFEST, man)
        totals.add(row)
        bar.update(row["input_points"])
        bar.set_postfix(reduction=f"{totals.input_points / max(totals.nodes, 1):.1f}x", max_err=f"{totals.max_ratio:.3f} tol", refresh=False)

    length = steps = 0.0  # of the input polylines: the default step of a streamline output
    try:
        for i, pl in enumerate(read_chunks(input_path, chunk)):
            n_chunks = i + 1
            length, steps = length + pl.arc_length(), steps + pl.num_points - len(pl)
            if pl.value is not None and value_range is None:
                allv = np.concatenate(pl.value)
                value_range = (float(allv.min()), float(allv.max()))
            if pl.radius is None:  # one default radius for the whole file: the first chunk's
                radius = pl.default_radius() if radius is None else radius
                pl = dataclasses.replace(pl, radius=tuple(np.full(len(p), radius) for p in pl.points))
            if i in done:
                continue
            if max_chunks is not None and new >= max_chunks:
                stopped = True
                break
            new += 1
            task = dict(tol=tol, relative=relative, smooth=smooth, prune=prune, config=config, value_range=value_range)
            if workers <= 1:
                record(i, _fit_tagged(pl, work / _chunk_name(i), task))
                continue
            if pool is None and held is None:  # a single chunk is fitted here: no processes to start
                held = (i, pl, task)
                continue
            if pool is None:  # a second chunk: processes that import tubejax once, then take chunks
                import multiprocessing

                pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
                pending.append((held[0], pool.submit(_fit_tagged, held[1], work / _chunk_name(held[0]), held[2])))
                held = None
            pending.append((i, pool.submit(_fit_tagged, pl, work / _chunk_name(i), task)))
            while len(pending) > workers:  # bounded memory: at most workers + 1 chunks in flight
                j, fut = pending.popleft()
                record(j, fut.result())
        while pending:
            j, fut = pending.popleft()
            record(j, fut.result())
        if held is not None:
            record(held[0], _fit_tagged(held[1], work / _chunk_name(held[0]), held[2]))
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    complete = not stopped and n_chunks > 0 and all(i in done for i in range(n_chunks))
    own = peak_rss_mib()
    workers_peak = sum(v for k, v in worker_peak.items() if k != os.getpid())
    totals.info.update(
        peak_rss_mib=own + workers_peak, peak_rss_mib_main=own, peak_rss_mib_workers=workers_peak, workers=int(workers), complete=bool(complete), work=str(work), chunks_total=n_chunks if complete else None
    )
    if complete:
        options = dict(save_options or {})
        if output_path.suffix.lower() in STREAMING_SUFFIXES and options.get("step") is None and options.get("chord_error") is None:
            options["step"] = length / max(steps, 1.0)
        totals.info["save_options"] = options
        with atomic_group():
            save(output_path, join_chunks(work, n_chunks), **options)
            if on_output is not None:
                on_output(totals)
        if not keep_work:
            shutil.rmtree(work, ignore_errors=True)
    return totals


def _tagged(result):
    """A chunk's result with the peak memory tagged by the process that fitted it."""
    row, message, peak = result
    return row, message, (peak, os.getpid())


def _fit_tagged(pl, path, task):
    return _tagged(fit_chunk_file(pl, path, **task))
