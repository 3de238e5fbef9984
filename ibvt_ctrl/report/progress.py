"""Progress of long work, shown on a stream: tqdm bars on a terminal, plain lines in a log.

The library reports progress through callbacks (``progress(done, total)``, or
``progress(message)`` for status lines) and writes nothing itself; this is the display
the command line hands them. On a terminal each counter is a tqdm bar with its rate and
an estimate of the time left; elsewhere (a CI log, a pipe) a counter prints a plain line
at most every ``line_interval_s`` seconds, and when it completes, with the same
estimate, so that a log shows how far the work is without carriage returns.
"""
from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

__all__ = ["ProgressDisplay", "eta_text"]


def eta_text(seconds: float | None) -> str:
    """``"about 1 min 20 s left"`` style text for a remaining time (``""`` when unknown)."""
    if seconds is None or not seconds == seconds or seconds < 0:  # None, NaN, negative
        return ""
    s = int(round(seconds))
    return f"about {s // 60} min {s % 60} s left" if s >= 60 else f"about {s} s left"


def _terminal_columns(stream) -> int:
    """Width of the terminal behind ``stream`` (0 when unknown: a pseudo-terminal without a
    size, where tqdm draws nothing, gets plain lines)."""
    import os

    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


class ProgressDisplay:
    """Status lines and progress counters on ``stream``.

    Parameters
    ----------
    stream : text stream, optional
        Default ``sys.stderr`` (standard output stays for results).
    enabled : bool
        False shows nothing (``--no-progress``).
    bars : bool, optional
        tqdm bars (default: when ``stream`` is a terminal with a known width and tqdm is
        installed); otherwise plain lines.
    line_interval_s : float
        Least time between two plain lines of one counter [s].
    """

    def __init__(self, stream: TextIO | None = None, *, enabled: bool = True,
                 bars: bool | None = None, line_interval_s: float = 10.0):
        self.stream = sys.stderr if stream is None else stream
        self.enabled = bool(enabled)
        if bars is None:
            isatty = getattr(self.stream, "isatty", None)
            bars = bool(isatty and isatty()) and _terminal_columns(self.stream) > 0
        if bars:
            try:
                import tqdm  # noqa: F401
            except ImportError:  # pragma: no cover - tqdm is a dependency
                bars = False
        self.bars = bars
        if not line_interval_s > 0:
            raise ValueError(f"line_interval_s = {line_interval_s!r} must be > 0")
        self.line_interval_s = float(line_interval_s)

    def message(self, text: str) -> None:
        """One status line (written above any bar in progress)."""
        if not self.enabled:
            return
        if self.bars:
            from tqdm import tqdm

            tqdm.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def counter(self, label: str, unit: str = "runs") -> Callable[[float, float], None]:
        """A ``progress(done, total)`` callable showing ``label``'s progress.

        ``done`` and ``total`` may be floats (simulated seconds, say, with ``unit="s"``).
        The bar or the last line is closed when ``done >= total``.
        """
        if not self.enabled:
            return lambda done, total: None
        if self.bars:
            return self._bar(label, unit)
        return self._lines(label, unit)

    def _bar(self, label: str, unit: str):
        from tqdm import tqdm

        state = {"bar": None}

        def update(done: float, total: float) -> None:
            bar = state["bar"]
            if bar is None:
                bar = state["bar"] = tqdm(total=total, desc=f"  {label}", unit=unit,
                                          file=self.stream, leave=False, dynamic_ncols=True,
                                          bar_format="{desc}: {percentage:3.0f}%|{bar}| "
                                                     "{n:.4g}/{total:.4g} " + unit +
                                                     " [{elapsed}<{remaining}]")
            bar.total = total
            bar.n = done
            bar.refresh()
            if done >= total:
                bar.close()
                state["bar"] = None

        return update

    def _lines(self, label: str, unit: str):
        start = time.perf_counter()
        state = {"last": None, "closed": False}

        def update(done: float, total: float) -> None:
            now = time.perf_counter()
            finished = done >= total
            if state["closed"] or (not finished and state["last"] is not None
                                   and now - state["last"] < self.line_interval_s):
                return
            if state["last"] is None and not finished and now - start < self.line_interval_s:
                return   # nothing worth a line yet: short work prints only its last line
            state["last"] = now
            state["closed"] = finished
            elapsed = now - start
            left = elapsed * (total - done) / done if done > 0 and not finished else None
            pct = 100.0 * done / total if total else 100.0
            tail = f", {eta_text(left)}" if left is not None else ""
            print(f"  {label}: {done:.4g}/{total:.4g} {unit} ({pct:.0f} %), "
                  f"{elapsed:.0f} s{tail}", file=self.stream, flush=True)

        return update
