"""Liveness by deadlines on the streams a node already receives (no extra heartbeat topic).

A stream that was heard must be heard again within its deadline; one that is not is a miss,
reported once, with its name and how long it has been silent, until it is heard again. Pure:
the caller passes the clock's time, so the same class serves a bridge watching the planner's
PlannerStatus and a planner watching the bridges' MotorState or JointState streams.

Why not the DDS deadline QoS: the same check would need every publisher to offer a deadline
at least as tight (an incompatible offer silently loses the subscription), and a deadline
event says only that a period passed, not that the stream had started. A deadline here is
the period the stream promises plus the margin its jitter needs.
"""
from __future__ import annotations

import math
from typing import NamedTuple


class Miss(NamedTuple):
    name: str
    silent_s: float       # since the stream was last heard
    deadline_s: float


class _Watch:
    __slots__ = ("deadline_s", "heard_s", "missed")

    def __init__(self, deadline_s: float, now_s: float):
        self.deadline_s, self.heard_s, self.missed = deadline_s, now_s, False


class Deadlines:
    """Named streams, each with a deadline; check() gives the new misses."""

    def __init__(self):
        self._watches: dict[str, _Watch] = {}

    def watch(self, name: str, deadline_s: float, now_s: float) -> None:
        """Expect name within deadline_s from now on (again: restarts its clock)."""
        if not (math.isfinite(deadline_s) and deadline_s > 0):
            raise ValueError(f"deadline of {name!r} must be a positive number of seconds, got {deadline_s!r}")
        self._watches[name] = _Watch(deadline_s, now_s)

    def forget(self, name: str) -> None:
        self._watches.pop(name, None)

    def watching(self, name: str) -> bool:
        return name in self._watches

    def heard(self, name: str, now_s: float) -> None:
        watch = self._watches.get(name)
        if watch is not None:
            watch.heard_s, watch.missed = now_s, False

    def check(self, now_s: float) -> list[Miss]:
        """The streams silent past their deadline that were not reported since last heard."""
        misses = []
        for name, watch in self._watches.items():
            silent = now_s - watch.heard_s
            if not watch.missed and silent > watch.deadline_s:
                watch.missed = True
                misses.append(Miss(name, silent, watch.deadline_s))
        return misses
