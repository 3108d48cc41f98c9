"""The run folder: its configuration file and the chunk records a run resumes from.

A folder holds `config.json` (the `StudyConfig`) and `chunks.jsonl`, one JSON record per
finished chunk (`process_chunk`), appended, flushed and fsynced as each chunk finishes. An
interrupted run loses only the chunks in progress: `prepare` reads the records on file (a
torn last line is dropped) and the run skips them. With `jax.distributed` initialised only
process 0 writes (`writer`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax

from ..io import atomic_write
from ._config import StudyConfig

CHUNKS_FILE = "chunks.jsonl"
CONFIG_FILE = "config.json"


def writer() -> bool:
    """Does this process write the run's files?"""
    return jax.process_index() == 0


def read_chunks(path: Path) -> dict:
    """Chunk records on file by index; a torn or unreadable line is dropped."""
    out = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            out[int(rec["chunk"])] = rec
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue
    return out


def chunks_on_file(config: StudyConfig, out) -> int:
    """How many of `config`'s chunks folder `out` already holds (0 for a new folder)."""
    return sum(1 for k in read_chunks(Path(out) / CHUNKS_FILE) if k < config.n_chunks)


def prepare(config: StudyConfig, out) -> dict:
    """Create or reopen the run folder; returns the chunk records already done."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / CONFIG_FILE
    if cfg_path.exists():
        on_file = json.loads(cfg_path.read_text())
        try:  # fields added since that run take their defaults
            on_file = StudyConfig(**on_file).as_dict()
        except (TypeError, ValueError):
            pass
        if on_file != config.as_dict():
            raise ValueError(f"{out} holds a run with another configuration ({cfg_path}); use another output folder")
    elif writer():
        with atomic_write(cfg_path, "w") as fh:
            json.dump(config.as_dict(), fh, indent=1)
    done = {k: v for k, v in read_chunks(out / CHUNKS_FILE).items() if k < config.n_chunks}
    if writer():  # rewrite without a torn last line, so appends start on a fresh line
        with atomic_write(out / CHUNKS_FILE, "w") as fh:
            for k in sorted(done):
                fh.write(json.dumps(done[k]) + "\n")
    return done


def append_record(fh, record: dict) -> None:
    """Append one chunk record to the open chunk file, durably (flush and fsync)."""
    fh.write(json.dumps(record) + "\n")
    fh.flush()
    os.fsync(fh.fileno())
