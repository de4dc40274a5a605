"""Progress bars that suit where the output goes.

On a terminal: tqdm. Elsewhere (a log file, ``make demo > log``, a CI job) tqdm's
carriage-return redraws pile up into megabytes of one "line", so a plain line is printed
instead, at most every :data:`LINE_INTERVAL_S` seconds or :data:`LINE_FRACTION` of the work,
and once at the end.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Iterable, Iterator

LINE_INTERVAL_S = 30.0
LINE_FRACTION = 0.1


def progress_bar(
    iterable: Iterable | None = None,
    *,
    total: int | None = None,
    desc: str = "",
    unit: str = "it",
    initial: int = 0,
    disable: bool = False,
    file: Any = None,
):
    """A tqdm bar on a terminal, a :class:`ProgressLines` elsewhere; both iterate, ``update``,
    ``set_postfix``, ``close`` and work as context managers."""
    stream = sys.stderr if file is None else file
    if not disable and stream.isatty():
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, initial=initial, dynamic_ncols=True, file=stream)
    return ProgressLines(iterable, total=total, desc=desc, unit=unit, initial=initial, disable=disable, file=stream)


class ProgressLines:
    """The subset of tqdm's interface the project uses, printing whole lines at a modest rate."""

    def __init__(self, iterable: Iterable | None = None, *, total: int | None = None, desc: str = "", unit: str = "it",
                 initial: int = 0, disable: bool = False, file: Any = None, clock=time.monotonic):
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.total, self.desc, self.unit, self.disable = total, desc, unit, disable
        self.file = sys.stderr if file is None else file
        self.clock = clock
        self.n = self.initial = initial
        self.postfix = ""
        self.start = self.last_time = clock()
        self.last_n = initial
        self.closed = False

    def __iter__(self) -> Iterator:
        for item in self.iterable or ():
            yield item
            self.update(1)
        self.close()

    def __enter__(self) -> "ProgressLines":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def set_postfix(self, refresh: bool = True, **values: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = s

    def update(self, n: int = 1) -> None:
        self.n += n
        now = self.clock()
        due = now - self.last_time >= LINE_INTERVAL_S
        if self.total:
            step = max(1, int(self.total * LINE_FRACTION))
            due = due or self.n // step > self.last_n // step
        if due:
            self._line(now)

    def close(self) -> None:
        if not self.closed and self.n != self.last_n:
            self._line(self.clock())
        self.closed = True

    def _line(self, now: float) -> None:
        self.last_time, self.last_n = now, self.n
        if self.disable:
            return
        elapsed = now - self.start
        done = self.n - self.initial
        rate = f", {done / elapsed:.2f} {self.unit}/s" if elapsed > 0 and done else ""
        of = f"/{self.total} {self.unit} ({100 * self.n / self.total:.0f} %)" if self.total else f" {self.unit}"
        postfix = f", {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {self.n}{of}, {elapsed:.0f} s{rate}{postfix}", file=self.file, flush=True)


def warn(message: str) -> None:
    """A warning line on stderr, flushed at once (beside a progress bar)."""
    print(f"warning: {message}", file=sys.stderr, flush=True)
