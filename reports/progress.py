"""Progress on stderr for the commands that take more than a second: the stage running and the time left.

A run is a list of stages with their expected durations (measured on the paper's robot on a
two-core machine). Inside a stage the bar advances with the clock, up to 95 % of the stage's
expected share, and jumps to its end when the stage ends; tqdm's time left (work remaining over
the rate observed so far, ``smoothing=0``) so corrects itself on a faster or slower machine or
robot. Nothing is written to stdout; ``enabled=False`` (``--quiet``) writes nothing at all.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from typing import IO, Iterator, Sequence

__all__ = ["Progress"]

_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {elapsed} elapsed, about {remaining} left"

#: Seconds between updates of the bar inside a stage.
_TICK_S = 0.5

#: The share of a stage's expected time the clock may fill before the stage ends.
_CAP = 0.95


class Progress:
    """A progress bar over named stages, ``with progress.stage(label): ...`` around each.

    ``stages``: ``(label, expected seconds)`` in order; a stage not listed counts one second.
    """

    def __init__(self, command: str, stages: Sequence[tuple[str, float]], *, enabled: bool = True,
                 file: IO[str] | None = None) -> None:
        self.command = command
        self.expected = {label: max(float(s), 1e-3) for label, s in stages}
        self._done = 0.0
        self._lock = threading.Lock()
        self._bar = None
        if enabled:
            from tqdm import tqdm
            self._bar = tqdm(total=sum(self.expected.values()) or 1.0, desc=f"ddc {command}",
                             file=file or sys.stderr, bar_format=_FORMAT, smoothing=0, leave=False,
                             dynamic_ncols=True, mininterval=0.0)

    @contextlib.contextmanager
    def stage(self, label: str) -> Iterator[None]:
        """Show ``label`` while the block runs; advance the bar by the stage's expected share."""
        if self._bar is None:
            yield
            return
        start, span = self._done, self.expected.get(label, 1.0)
        self._show(start, label)
        stop = threading.Event()
        ticker = threading.Thread(target=self._tick, args=(start, span, stop), daemon=True)
        ticker.start()
        try:
            yield
        finally:
            stop.set()
            ticker.join()
            self._done = start + span
            self._show(self._done)

    def _tick(self, start: float, span: float, stop: threading.Event) -> None:
        t0 = time.monotonic()
        while not stop.wait(_TICK_S):
            self._show(start + min(time.monotonic() - t0, _CAP * span))

    def _show(self, n: float, label: str | None = None) -> None:
        with self._lock:
            if label is not None:
                self._bar.set_description_str(f"ddc {self.command}: {label}", refresh=False)
            self._bar.n = min(n, self._bar.total)
            self._bar.refresh()

    def close(self) -> None:
        """Clear the bar (it leaves nothing behind on a terminal)."""
        if self._bar is not None:
            with self._lock:
                self._bar.close()
            self._bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
