"""Progress of long work, as the command line shows it.

The computing functions (:func:`ebm.pipeline.run`, :func:`ebm.diagnosis.diagnose`,
:func:`ebm.flighttest.simulate_campaign`) report progress through a callback
``progress(stage, item, done, total)``: the stage (``estimate``, ``validate``,
a hypothesis pass, ...), the item it starts (a maneuver's or a hypothesis'
name), how many items of the stage are done before it, and how many the stage
has.  :class:`Progress` is such a callback for a terminal: a bar per stage
(tqdm) when its stream is a terminal, one plain line per item otherwise (a log
file, a CI job), nothing when quiet.
"""
from __future__ import annotations

import shutil
import sys
import time
from typing import Callable, TextIO

__all__ = ["Progress", "ProgressCallback", "nested"]

#: ``progress(stage, item, done, total)``
ProgressCallback = Callable[[str, str, int, int], None]


def nested(progress: ProgressCallback | None, prefix: str) -> ProgressCallback | None:
    """``progress`` with ``prefix`` before each stage (work inside other work: an augmented run's estimates)."""
    if progress is None:
        return None
    return lambda stage, item, done, total: progress(f"{prefix}{stage}", item, done, total)


class Progress:
    """Shows ``progress(stage, item, done, total)`` calls on ``stream`` (default stderr).

    On a terminal each stage is a bar with its count, rate and the item in work; when the stage changes
    the finished bar stays on screen.  Not on a terminal, each call is one line ``stage  done+1/total
    item  (elapsed s)``.  ``quiet`` shows nothing.  Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, stream: TextIO | None = None, quiet: bool = False, terminal: bool | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        isatty = getattr(self.stream, "isatty", None)
        self.terminal = bool(isatty and isatty()) if terminal is None else terminal
        self._bar = None
        self._stage: str | None = None
        self._t0 = time.perf_counter()

    def __call__(self, stage: str, item: str, done: int, total: int) -> None:
        if self.quiet:
            return
        if not self.terminal:
            elapsed = time.perf_counter() - self._t0
            print(f"  {stage:12s} {done + 1}/{total} {item}  ({elapsed:.0f} s)", file=self.stream, flush=True)
            return
        if stage != self._stage or self._bar is None:
            self._finish()
            from tqdm import tqdm

            # a terminal that reports no size (a pty nobody sized) would get a bar of width 0
            width = shutil.get_terminal_size(fallback=(100, 24)).columns or 100
            self._bar = tqdm(total=total, desc=f"{stage:12s}", file=self.stream, leave=True, ncols=width,
                             bar_format="{desc} {bar} {n_fmt}/{total_fmt}{postfix} [{elapsed}<{remaining}]")
            self._stage = stage
        if total != self._bar.total:
            self._bar.total = total
        self._bar.set_postfix_str(item, refresh=False)
        self._bar.update(done - self._bar.n)  # redraws at most every tqdm's mininterval

    def _finish(self) -> None:
        if self._bar is not None:
            self._bar.n = self._bar.total
            self._bar.set_postfix_str("done", refresh=False)
            self._bar.close()
            self._bar = None
            self._stage = None

    def close(self) -> None:
        """End the current bar (shown as complete)."""
        self._finish()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
