"""Spindle-synchronised motion G33 and rigid tapping G33.1 (LinuxCNC files), as plain feed moves.

LinuxCNC slaves these moves to a spindle encoder: the axes advance K per spindle revolution.
This project's machines have no spindle encoder, so the move runs at the nominal feed
S * K (S the modal spindle speed in rpm) and the check summary warns about it: the planner
cannot follow a real spindle that runs slower or faster than commanded.

G33.1 (LinuxCNC's RIGID_TAP): feed to the end point, come to rest while the spindle reverses,
feed back to the start at I times the feed (I < 1 counts as 1, as LinuxCNC), and come to rest
again while the spindle reverses back. LinuxCNC's overshoot past both ends while the spindle
stops and reverses depends on the spindle's deceleration, which is not known here: the moves
end exactly at the two points.
"""
from __future__ import annotations

SPINDLE_SYNC = 33    # motion value of G33
RIGID_TAP = 331      # motion value of G33.1
SYNCHRONISED = (SPINDLE_SYNC, RIGID_TAP)
M_SPINDLE_DIRECTION = {30: 1, 40: -1, 50: 0}   # M3 clockwise, M4 counter-clockwise, M5 stop


class SpindleError(ValueError):
    """A synchronised move that cannot run; the message says why."""


class Spindle:
    """The modal spindle state a synchronised move needs: S (rpm) and M3/M4/M5."""

    def __init__(self):
        self.speed_rpm: float | None = None   # the last S word
        self.direction = 0                    # 1 M3, -1 M4, 0 stopped (M5, or never started)

    def set_speed(self, rpm: float) -> None:
        self.speed_rpm = rpm

    def set_direction(self, m_key: int) -> None:
        self.direction = M_SPINDLE_DIRECTION[m_key]

    def feed_m_s(self, name: str, pitch_m: float) -> float:
        """The nominal feed (m/s) of a synchronised move of pitch_m per revolution."""
        if not pitch_m > 0.0:
            raise SpindleError(f"{name} needs K (distance per spindle revolution) > 0")
        if self.direction == 0:
            raise SpindleError(f"{name} with the spindle stopped: start it with M3 or M4 first")
        if self.speed_rpm is None:
            raise SpindleError(f"{name} with no spindle speed: set S (rpm) first")
        if not self.speed_rpm > 0.0:
            raise SpindleError(f"{name} at spindle speed S{self.speed_rpm:g}: S must be > 0")
        return self.speed_rpm / 60.0 * pitch_m


def return_scale(i_word: float | None) -> float:
    """G33.1's I: the return move's speed multiplier, values below 1 taken as 1 (LinuxCNC)."""
    return 1.0 if i_word is None else max(1.0, i_word)


def tap_moves(start, end, feed_m_s: float, scale: float) -> list[tuple[list[float], float]]:
    """The two moves of one G33.1, (end point, feed m/s) in machine metres; the machine comes
    to rest after each while the spindle reverses."""
    return [(list(end), feed_m_s), (list(start), feed_m_s * scale)]
