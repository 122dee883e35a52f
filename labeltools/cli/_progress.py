"""Progress on stderr: a bar on a terminal, periodic plain lines in logs, or nothing.

The mode comes from ``--progress`` (``auto`` by default: ``bar`` when stderr is a terminal,
``plain`` when it is not: CI, cluster logs, ``| tee``), or ``LABELTOOLS_PROGRESS``;
``-q`` turns it off. Rules, the same in both modes:

* a rate and an ETA are shown only once they mean something: after
  :data:`ETA_MIN_FRACTION` of the work **and** :data:`ETA_MIN_SECONDS` of wall time;
* ``plain`` stays silent for work shorter than :data:`ETA_MIN_SECONDS` (or the interval,
  if shorter); after that it prints one line every ``LABELTOOLS_PROGRESS_INTERVAL`` seconds
  (default :data:`PLAIN_INTERVAL_S`) and a last line with the total time; ``bar`` redraws one
  line at most :data:`BAR_HZ` times a second;
* work that reports no progress (a dataset-wide step) gets a ``started`` line once it has
  taken :data:`ETA_MIN_SECONDS`, and the last line;
* work that fails ends without a "done" line (the error says what happened).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import IO, Literal, TypeAlias

__all__ = [
    "BAR_HZ",
    "ETA_MIN_FRACTION",
    "ETA_MIN_SECONDS",
    "MODES",
    "PLAIN_INTERVAL_S",
    "Mode",
    "Progress",
    "resolve_mode",
]

Mode: TypeAlias = Literal["auto", "bar", "plain", "none"]
MODES: tuple[Mode, ...] = ("auto", "bar", "plain", "none")
ETA_MIN_FRACTION = 0.05
ETA_MIN_SECONDS = 2.0
PLAIN_INTERVAL_S = 10.0
BAR_HZ = 10.0
_BAR_WIDTH = 28


def resolve_mode(mode: str | None, *, quiet: bool, stream: IO[str]) -> Mode:
    """The mode to use: ``none`` when quiet, else ``mode`` (``auto``: by the stream)."""
    chosen = (mode or os.environ.get("LABELTOOLS_PROGRESS") or "auto").lower()
    if chosen not in MODES:
        chosen = "auto"
    if quiet or chosen == "none":
        return "none"
    if chosen == "auto":
        return "bar" if stream.isatty() else "plain"
    return chosen  # type: ignore[return-value]


def _duration(seconds: float) -> str:
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Counts work done and reports it on ``stream``; call :meth:`update`, then :meth:`close`.

    Args:
        length: the amount of work (None: unknown; then only counts and rate are shown).
        label: what is being done ("tracking").
        mode: ``bar``, ``plain`` or ``none`` (see :func:`resolve_mode`).
        clock: seconds, monotonic (tests pass a fake one).
    """

    def __init__(
        self,
        length: int | None,
        label: str,
        mode: Mode,
        *,
        stream: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        interval_s: float | None = None,
        items: int | None = None,
        item_word: str = "recordings",
    ) -> None:
        self.length = length if length is None or length > 0 else None
        self.label = label
        self.items = items
        """How many recordings (or sessions) the work is of: shown as ``3/8 recordings``."""
        self.items_done = 0
        self.item_word = item_word
        self.mode = mode
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        env = os.environ.get("LABELTOOLS_PROGRESS_INTERVAL")
        self.interval_s = (
            interval_s if interval_s is not None else float(env) if env else PLAIN_INTERVAL_S
        )
        self.done = 0
        self.started = clock()
        # Plain lines begin once the work has taken a while; then one per interval.
        self._last = self.started + min(ETA_MIN_SECONDS, self.interval_s) - self.interval_s
        self._printed = False
        self._closed = False
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        if mode == "bar":
            self._draw()
        elif mode == "plain":
            # Work that reports no progress (or not yet) still says it started, once it
            # has taken a while: a log that stays silent for minutes looks hung.
            delay = min(ETA_MIN_SECONDS, self.interval_s)
            self._timer = threading.Timer(delay, self._started_line)
            self._timer.daemon = True
            self._timer.start()

    def _started_line(self) -> None:
        with self._lock:
            if not self._printed and not self._closed:
                self._printed = True
                what = f" ({self.length:,} to do)" if self.length is not None else ""
                self._write(f"{self.label}: started{what}\n")

    def _stop_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()

    def update(self, n: int) -> None:
        """``n`` more units done."""
        if self.mode == "none" or n <= 0:
            self.done += max(n, 0)
            return
        self.done += n
        now = self.clock()
        if self.mode == "plain" and now - self._last >= self.interval_s:
            self._last = now
            with self._lock:
                self._printed = True
                self._write(self.status(now) + "\n")
        elif self.mode == "bar" and now - self._last >= 1.0 / BAR_HZ:
            self._last = now
            self._draw(now)

    def item_done(self) -> None:
        """One more recording finished (its units came through :meth:`update`)."""
        self.items_done += 1
        if self.mode == "plain" and self.items is not None:
            now = self.clock()
            if now - self._last >= self.interval_s:
                self._last = now
                with self._lock:
                    self._printed = True
                    self._write(self.status(now) + "\n")
        elif self.mode == "bar":
            self._draw()

    def close(self) -> None:
        """The last line: what was done, in how long (plain: only after a long run)."""
        self._stop_timer()
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self.mode == "none":
            return
        now = self.clock()
        if self.mode == "plain" and not self._printed and now - self.started < ETA_MIN_SECONDS:
            return
        took = _duration(now - self.started)
        count = f"{self.done:,}" + (f"/{self.length:,}" if self.length is not None else "")
        end = f"{self.label}: done, {count} in {took}"
        if self.mode == "bar":
            self._write("\r" + end.ljust(_BAR_WIDTH + 40) + "\n")
        else:
            self._write(end + "\n")

    def abort(self) -> None:
        """The work failed: end the bar's line so the error starts on its own; no summary."""
        self._stop_timer()
        with self._lock:
            if not self._closed and self.mode == "bar":
                self._write("\n")
            self._closed = True

    def status(self, now: float | None = None) -> str:
        """``tracking: 120/600 (20%), 65.2/s, ETA 0:07`` (rate and ETA once meaningful)."""
        now = self.clock() if now is None else now
        elapsed = now - self.started
        parts = [f"{self.done:,}" + (f"/{self.length:,}" if self.length is not None else "")]
        fraction = self.done / self.length if self.length else None
        if fraction is not None:
            parts[0] += f" ({min(fraction, 1.0):.0%})"
        if self._meaningful(fraction, elapsed):
            rate = self.done / elapsed
            parts.append(f"{rate:,.1f}/s")
            if fraction is not None and rate > 0 and self.length is not None:
                parts.append(f"ETA {_duration(max(0, self.length - self.done) / rate)}")
        if self.items is not None:
            parts.append(f"{self.items_done}/{self.items} {self.item_word}")
        return f"{self.label}: " + ", ".join(parts)

    def _meaningful(self, fraction: float | None, elapsed: float) -> bool:
        if elapsed < ETA_MIN_SECONDS or self.done <= 0:
            return False
        return fraction is None or fraction >= ETA_MIN_FRACTION

    def _draw(self, now: float | None = None) -> None:
        text = self.status(now)
        if self.length:
            filled = min(_BAR_WIDTH, math.floor(_BAR_WIDTH * self.done / self.length))
            bar = "[" + "#" * filled + "-" * (_BAR_WIDTH - filled) + "] "
            label, _, rest = text.partition(": ")
            text = f"{label}: {bar}{rest}"
        self._write("\r" + text.ljust(_BAR_WIDTH + 40))

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed pipe must not fail the work
            self.mode = "none"
