"""The large root study: chunked, resumable, sharded across devices or worker processes.

`run(config, out)` processes `config.n_chunks` chunks of `config.chunk` cases; every chunk
is a pure function of (config, i) (`_chunk.process_chunk`), so the chunks may run in any
place and order and the report is the same:

- in this process, over every device (`jax.sharding`, one mesh axis "cases"; with
  `jax.distributed` initialised over every process's devices, process 0 writing);
- or in `workers` worker processes (spawned, one chunk each at a time), which also runs
  the host work (certified recounts) in parallel: on a CPU machine one worker per core.

Records are appended to `out/chunks.jsonl` in chunk order as they finish (`_resume`); an
interrupted run loses only the chunks in progress and a rerun with the same config and
folder skips the chunks on file. The report (`_report.build_report`) is built from the
chunk records alone, in chunk order.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
from pathlib import Path

import jax

from ._certified import require_x64
from ._chunk import process_chunk
from ._config import StudyConfig
from ._report import build_report, write_outputs
from ._resume import CHUNKS_FILE, append_record, prepare, writer


#: The parent's settings of JAX's persistent compilation cache that workers take over.
_CACHE_OPTIONS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")


def _worker_init(cache: tuple) -> None:
    """A worker process: float64, the parent's persistent compilation cache, and Ctrl-C
    left to the parent (which stops the pool)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    jax.config.update("jax_enable_x64", True)
    for name, value in cache:
        jax.config.update(name, value)


def _worker_chunk(args) -> dict:
    config, index = args
    return process_chunk(config, index)


def _records(config: StudyConfig, todo: list, workers: int):
    """(index, record) of every chunk in `todo`, in that order."""
    if workers == 1 or len(todo) < 2:
        for i in todo:
            yield i, process_chunk(config, i)
        return
    cache = tuple((k, getattr(jax.config, k)) for k in _CACHE_OPTIONS if getattr(jax.config, k))
    pool = multiprocessing.get_context("spawn").Pool(min(workers, len(todo)), initializer=_worker_init, initargs=(cache,))
    try:
        for i, rec in zip(todo, pool.imap(_worker_chunk, [(config, i) for i in todo])):
            yield i, rec
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def run(config: StudyConfig, out, *, progress: bool = True, max_chunks: int | None = None, workers: int = 1) -> dict:
    """Run (or resume) a study in folder `out`; returns the report (also written there).

    `max_chunks` stops after that many new chunks (the run stays resumable); the report
    returned then covers the chunks done so far. `workers` > 1 runs the chunks in that many
    spawned processes (single-process JAX only); the records are the same.
    """
    require_x64()
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if workers > 1 and jax.process_count() > 1:
        raise ValueError("workers > 1 needs a single JAX process; with jax.distributed the processes share the chunks' devices instead")
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
    out = Path(out)
    done = prepare(config, out)
    todo = [i for i in range(config.n_chunks) if i not in done]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    bar = tqdm(total=config.n_chunks * config.chunk, initial=len(done) * config.chunk, unit="case", unit_scale=True, disable=not progress, desc="root study")
    with open(out / CHUNKS_FILE, "a") as fh:
        for i, rec in _records(config, todo, workers):
            done[i] = rec
            if writer():
                append_record(fh, rec)
            bar.update(config.chunk)
            bar.set_postfix(uncertain=rec["checker"]["uncertain_intervals"])
    bar.close()
    report = build_report(config, [done[k] for k in sorted(done)])
    elapsed = time.perf_counter() - t_start
    # Elapsed time of this invocation over the chunks it ran (a resumed run's earlier chunks excluded).
    report["timing"] |= {"workers": workers, "chunks_run": len(todo), "run_wall_s": elapsed, "cases_per_s": len(todo) * config.chunk / max(elapsed, 1e-9)}
    if writer():
        write_outputs(report, out)
    return report
