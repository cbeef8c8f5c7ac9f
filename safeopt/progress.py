"""Progress of long loops and long steps: a tqdm bar on a terminal, plain lines in a log.

:func:`progress` wraps an iterable. When stderr is a terminal it is a tqdm bar (on stderr); otherwise
(a log file, a pipe, CI) it writes one plain line ``"<desc>: <i>/<total> <unit> (<s> s)"`` to stderr at
most every ``every_s`` seconds and at the end, never a carriage return, so no step of a long loop
is silent for longer than ``every_s`` (s) plus one iteration.

:func:`heartbeat` wraps a step that is not a loop (imports, building a world, writing a GIF): while
it runs, a background thread writes ``"<desc>: still working (<s> s)"`` every ``every_s`` seconds
(plain lines, on a terminal too), and nothing when the step is over sooner.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

__all__ = ["progress", "heartbeat", "PLAIN_EVERY_S"]

#: Seconds between two plain progress lines.
PLAIN_EVERY_S = 1.5


def progress(iterable: Iterable, *, desc: str, total: int | None = None, unit: str = "it",
             every_s: float = PLAIN_EVERY_S, stream=None) -> Iterator:
    """``iterable``, reporting its progress (see the module docstring); ``stream`` (default stderr)."""
    out = sys.stderr if stream is None else stream
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)
    if stream is None and getattr(out, "isatty", lambda: False)():
        from tqdm import tqdm

        yield from tqdm(iterable, desc=desc, total=total, unit=unit, leave=False)
        return
    yield from _plain(iterable, desc=desc, total=total, unit=unit, every_s=every_s, out=out)


def _plain(iterable, *, desc, total, unit, every_s, out):
    t0 = last = time.perf_counter()
    of = f"/{total}" if total is not None else ""
    i = 0
    for i, item in enumerate(iterable, 1):
        yield item
        now = time.perf_counter()
        if now - last >= every_s:
            print(f"{desc}: {i}{of} {unit} ({now - t0:.0f} s)", file=out, flush=True)
            last = now
    if time.perf_counter() - t0 >= every_s:
        print(f"{desc}: done, {i} {unit} ({time.perf_counter() - t0:.0f} s)", file=out, flush=True)


@contextmanager
def heartbeat(desc: str, *, every_s: float = PLAIN_EVERY_S, stream=None, enabled: bool = True) -> Iterator[None]:
    """Run the ``with`` block, writing ``"<desc>: still working (<s> s)"`` to ``stream`` (default
    stderr) every ``every_s`` seconds until it ends; silent for a block shorter than ``every_s`` or
    with ``enabled`` False. The lines come from a daemon thread, so a block needs no hooks of its own
    (a single call that holds the GIL longer than ``every_s`` delays the line)."""
    if not enabled:
        yield
        return
    out = sys.stderr if stream is None else stream
    done = threading.Event()
    t0 = time.perf_counter()

    def beat() -> None:
        while not done.wait(every_s):
            print(f"{desc}: still working ({time.perf_counter() - t0:.0f} s)", file=out, flush=True)

    thread = threading.Thread(target=beat, name=f"heartbeat {desc}", daemon=True)
    try:  # a Ctrl-C at any point (the thread's start included) stops the thread, and never waits for long
        thread.start()
        yield
    finally:
        done.set()
        if thread.is_alive():
            thread.join(timeout=every_s + 1.0)
