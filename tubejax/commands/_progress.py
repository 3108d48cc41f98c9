"""A ticking elapsed-time line for steps that have no count to show (compiling and running
a JAX frame, a GL frame, a benchmark): a tqdm line on stderr refreshed twice a second,
removed when the step ends, so no run longer than a moment is silent. What the step prints
meanwhile goes through `tqdm.write`, above the line."""

from __future__ import annotations

import contextlib
import sys
import threading


@contextlib.contextmanager
def ticker(desc: str, enabled: bool = True):
    """Show `desc: <elapsed>` on stderr while the block runs (nothing when not `enabled`)."""
    if not enabled:
        yield
        return
    from tqdm import tqdm
    from tqdm.contrib import DummyTqdmFile

    bar = tqdm(desc=desc, bar_format="{desc}: {elapsed}", leave=False, file=sys.stderr)
    stop = threading.Event()

    def tick():
        while not stop.wait(0.5):
            bar.refresh()

    thread = threading.Thread(target=tick, daemon=True)
    thread.start()
    try:
        with contextlib.redirect_stdout(DummyTqdmFile(sys.stdout)):
            yield
    finally:
        stop.set()
        thread.join()
        bar.close()
