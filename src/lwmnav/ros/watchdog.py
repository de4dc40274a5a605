"""Time-keeping of the ROS nodes without ROS: how old an input is, when the next control step
is due, and which reasons to log. Every method takes ``now`` (seconds, any monotonic clock),
so the tests drive time themselves and a ROS 1 or ROS 2 adapter passes its own clock.
"""

from __future__ import annotations

import math


class Freshness:
    """When an input (the camera, the waypoints) last arrived, and whether it is stale: older
    than ``timeout_s``, or never seen."""

    def __init__(self, what: str, timeout_s: float):
        if not (timeout_s > 0 and math.isfinite(timeout_s)):
            raise ValueError(f"{what}: the timeout must be a finite number of seconds > 0. Got {timeout_s}")
        self.what = what
        self.timeout_s = float(timeout_s)
        self.last: float | None = None

    def mark(self, now: float) -> None:
        self.last = float(now)

    def age(self, now: float) -> float:
        return math.inf if self.last is None else float(now) - self.last

    def stale(self, now: float) -> str | None:
        """None while fresh, else why it is stale (for the log)."""
        if self.last is None:
            return f"no {self.what} yet"
        age = self.age(now)
        if age > self.timeout_s:
            return f"{self.what} stale: the last one is {age:.2f} s old (timeout {self.timeout_s:g} s)"
        return None


class Pacer:
    """A fixed control rate: :meth:`due` says whether a step is due and books the next one;
    :meth:`wait_s` how long to sleep until then. A late step (a slow navigator, a loaded
    computer) books the next one a full period later instead of firing a burst to catch up."""

    def __init__(self, rate_hz: float):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"the rate must be a finite number of Hz > 0. Got {rate_hz}")
        self.period_s = 1.0 / float(rate_hz)
        self.next: float | None = None

    def due(self, now: float) -> bool:
        if self.next is None or now >= self.next:
            late = self.next is not None and now - self.next > self.period_s
            self.next = (now if self.next is None or late else self.next) + self.period_s
            return True
        return False

    def wait_s(self, now: float) -> float:
        return 0.0 if self.next is None else max(0.0, self.next - now)


class ReasonLog:
    """Which hold reasons to log: a reason when it first appears (or differs from the last
    one), and the same reason again every ``repeat_s`` while it lasts, so a stale camera is
    reported at 1/``repeat_s`` Hz instead of at the control rate.

    ``by_kind``: reasons with the same text before their first colon are one reason (a stale
    camera's age changes every step); False: every distinct text is its own (each way an
    image message can be wrong is worth a line)."""

    def __init__(self, repeat_s: float = 5.0, by_kind: bool = True):
        self.repeat_s = float(repeat_s)
        self.by_kind = by_kind
        self.reason: str | None = None
        self.logged_at = -math.inf

    def should_log(self, reason: str | None, now: float, repeat: bool = True) -> bool:
        """Whether to log ``reason`` now (None: all clear). ``repeat`` False: only when it
        starts, for a state that is no fault (the robot stands at its goal)."""
        if reason is None:
            self.reason = None
            return False
        def key(text: str) -> str:
            return text.split(":")[0] if self.by_kind else text

        if self.reason is None or key(reason) != key(self.reason) or (repeat and now - self.logged_at >= self.repeat_s):
            self.reason, self.logged_at = reason, float(now)
            return True
        return False


__all__ = ["Freshness", "Pacer", "ReasonLog"]
