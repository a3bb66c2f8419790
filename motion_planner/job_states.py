"""The job's state machine, owned by gcode_ingest and published as JobStatus.state.

    LOADED --start--> RUNNING --pause--> PAUSED --resume--> RUNNING --finished--> DONE
    RUNNING, PAUSED --cancel--> STOPPING --at rest--> CANCELLED
    RUNNING, PAUSED --fault---> STOPPING --at rest--> FAILED
    LOADED --cancel--> CANCELLED;  any active state --emergency stop / planner error--> FAILED

STOPPING exists because a stop is not instant: the planner brings the machine to rest on its
path, and those setpoints still belong to the job (the bridges must take them). Only once the
planner reports the stop executed does the job end, so nothing streams for a finished job.
"""
from __future__ import annotations

IDLE, LOADED, RUNNING, DONE, FAILED, PAUSED, STOPPING, CANCELLED = range(8)
NAMES = {IDLE: "idle", LOADED: "loaded", RUNNING: "running", DONE: "done", FAILED: "failed",
         PAUSED: "paused", STOPPING: "stopping", CANCELLED: "cancelled"}
ACTIVE = (RUNNING, PAUSED, STOPPING)     # the planner may stream for the job
ENDED = (DONE, FAILED, CANCELLED)


class TransitionError(ValueError):
    """An operator request that does not apply to the job's state (the reason says why)."""


_EVENTS = {
    "start": ({LOADED}, RUNNING),
    "pause": ({RUNNING}, PAUSED),
    "resume": ({PAUSED}, RUNNING),
    "finished": ({RUNNING}, DONE),
    "cancel": ({RUNNING, PAUSED}, STOPPING),
    "fault": ({RUNNING, PAUSED, STOPPING}, STOPPING),
    "abort": ({LOADED, RUNNING, PAUSED, STOPPING}, FAILED),
}


def next_state(state: int, event: str) -> int:
    """The state after `event`; TransitionError when the event does not apply."""
    if event == "cancel" and state == LOADED:
        return CANCELLED
    if event not in _EVENTS:
        raise TransitionError(f"unknown job event {event!r}")
    allowed, target = _EVENTS[event]
    if state not in allowed:
        names = ", ".join(sorted(NAMES[s] for s in allowed))
        raise TransitionError(f"cannot {event} a job that is {NAMES.get(state, state)} (only when {names})")
    return target


def stopped_state(cause: str) -> int:
    """Where STOPPING ends once the machine is at rest: CANCELLED for an operator's cancel,
    FAILED for a fault."""
    return CANCELLED if cause == "cancel" else FAILED
