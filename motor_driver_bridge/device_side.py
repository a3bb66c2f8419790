"""The driver's end of the protocol, for the simulated firmware (and for tests of the host link).

It decodes host frames, tells duplicates apart with the sequence window, checks a command
against the driver state, encodes the driver's frames with its own sequence counter, and keeps
the received setpoint stream: contiguous, in order, with its gaps detected. The firmware model
itself (state machine, control loops, physics) is not here.
"""
from __future__ import annotations

import os
import tty
from collections import deque
from typing import Iterator, NamedTuple

from motor_driver_bridge import framing
from motor_driver_bridge.protocol import (
    CRC_BURST_LIMIT, CRC_BURST_WINDOW_US, HOST_TO_DRIVER, SEQ_WINDOW, SUCCESS, Ack, Fault,
    GetVersion, Message, MessageDecoder, MsgType, Result, SetpointBlock, State, to_wire)


class Command(NamedTuple):
    """A host frame as the driver sees it. message is None when nack is set."""
    seq: int
    flags: int
    message: Message | None
    duplicate: bool             # already executed: reply DUPLICATE, do nothing
    nack: Result | None = None  # UNKNOWN_TYPE or BAD_LENGTH for a frame that passed the CRC


class Sample(NamedTuple):
    index: int
    time_us: int
    position: float
    velocity: float
    acceleration: float
    final: bool = False         # the stream's last sample: hold it, go IDLE, STATUS STREAM_END


class SequenceWindow:
    """Which of the last SEQ_WINDOW host sequence numbers were executed (a 32-bit map)."""

    def __init__(self):
        self.last: int | None = None
        self.bits = 0

    def reset(self, seq: int) -> None:
        self.last, self.bits = seq, 1

    def seen(self, seq: int) -> bool:
        if self.last is None:
            return False
        behind = (self.last - seq) & 0xFFFF
        if behind < SEQ_WINDOW:
            return bool(self.bits >> behind & 1)
        return behind < 0x8000   # older than the window: cannot be a fresh command

    def mark(self, seq: int) -> None:
        if self.last is None:
            self.reset(seq)
            return
        ahead = (seq - self.last) & 0xFFFF
        if 0 < ahead < 0x8000:
            self.bits = ((self.bits << ahead) | 1) & ((1 << SEQ_WINDOW) - 1)
            self.last = seq
        elif (self.last - seq) & 0xFFFF < SEQ_WINDOW:
            self.bits |= 1 << ((self.last - seq) & 0xFFFF)


class BurstDetector:
    """CRC_BURST: CRC_BURST_LIMIT rejected frames within one fixed window of driver time."""

    def __init__(self, limit: int = CRC_BURST_LIMIT, window_us: int = CRC_BURST_WINDOW_US):
        self.limit, self.window_us = limit, window_us
        self._window_start = 0
        self._at_start = 0

    def update(self, rejected_total: int, now_us: int) -> bool:
        """True when the count of rejected frames in the current window reached the limit."""
        if now_us - self._window_start >= self.window_us:
            self._window_start = now_us - (now_us - self._window_start) % self.window_us
            self._at_start = rejected_total
        return rejected_total - self._at_start >= self.limit


class DeviceEndpoint:
    """Decode host frames, encode driver frames (ACK, TELEMETRY, STATUS, ...)."""

    def __init__(self):
        self.decoder = MessageDecoder(HOST_TO_DRIVER)
        self.window = SequenceWindow()
        self.seq = 0

    @property
    def rejected(self) -> int:
        """Frames dropped so far (bad COBS, CRC, length, type): Status.bad_frames."""
        return self.decoder.rejected

    def feed(self, data: bytes) -> Iterator[Command]:
        """The commands in data, in order. A generator: each one's duplicate flag is decided
        when it is reached, after the previous one was acked, so two copies of a command in
        one read are told apart. Consume it to the end."""
        for frame in self.decoder.feed(data):
            if frame.message is None:
                nack = (Result.UNKNOWN_TYPE if frame.problem == framing.UNKNOWN_TYPE
                        else Result.BAD_LENGTH)
                yield Command(frame.seq, frame.flags, None, False, nack)
                continue
            if isinstance(frame.message, GetVersion):
                self.window.reset(frame.seq)   # a new session; never a duplicate
                duplicate = False
            else:
                duplicate = self.window.seen(frame.seq)
            yield Command(frame.seq, frame.flags, frame.message, duplicate)

    def send(self, message: Message, ack: int = 0) -> bytes:
        """Wire bytes of a driver frame; ack is the host seq it answers (0 for none)."""
        wire = to_wire(message, self.seq, ack)
        self.seq = (self.seq + 1) & 0xFFFF
        return wire

    def ack(self, command: Command, result: Result, *, state: int, faults: int,
            driver_time_us: int, next_sample: int = 0, buffer_fill: int = 0,
            detail: int = 0) -> bytes:
        """Wire bytes of the ACK of command; a success marks its seq executed."""
        if result in SUCCESS:
            self.window.mark(command.seq)
        return self.send(Ack(result, state, faults, next_sample, buffer_fill, detail,
                             driver_time_us), ack=command.seq)


# Commands allowed in every state (the driver still nacks bad values).
ANY_STATE = frozenset({MsgType.GET_VERSION, MsgType.HEARTBEAT, MsgType.DISABLE, MsgType.HALT,
                       MsgType.CLEAR_FAULTS, MsgType.SET_TELEMETRY, MsgType.ESTOP})
# The states in which the other commands are allowed.
ALLOWED_STATES = {
    MsgType.CONFIGURE: {State.DISABLED},
    MsgType.ENABLE: {State.DISABLED, State.IDLE},
    MsgType.SETPOINTS: {State.IDLE, State.STREAMING},
    MsgType.CURRENT: {State.IDLE, State.CURRENT},
    MsgType.MEASURE_RL: {State.DISABLED},
}


def admit(message: Message, state: int, faults: int) -> tuple[Result, int]:
    """(result, detail) of the checks before a command runs (spec section 8); OK to run it."""
    problem = message.problem()
    if problem is not None:
        return Result.BAD_VALUE, type(message).offset_of(problem)
    msg_type = message.TYPE
    if msg_type in ANY_STATE:
        return Result.OK, 0
    if state == State.MEASURING:
        return Result.BUSY, 0
    if msg_type == MsgType.CONFIGURE:
        return (Result.OK if state == State.DISABLED else Result.WRONG_STATE), 0
    if faults & Fault.NOT_CONFIGURED:
        return Result.NOT_CONFIGURED, 0
    if faults:
        return Result.FAULT_ACTIVE, 0
    return (Result.OK if state in ALLOWED_STATES[msg_type] else Result.WRONG_STATE), 0


def admit_command(command: Command, state: int, faults: int) -> tuple[Result, int]:
    """admit() for a decoded frame: a frame the decoder nacked, or a duplicate, never runs."""
    if command.nack is not None:
        return command.nack, 0
    if command.duplicate:
        return Result.DUPLICATE, 0
    return admit(command.message, state, faults)


class SetpointStream:
    """The driver's setpoint buffer: samples held contiguously from the next one to execute.

    offer() stores a block or says why not (never storing past a gap); pop_due() hands out
    the samples whose time has come, in order; gap() tells when a due sample is missing.
    After the final sample is handed out the stream resets itself: next_sample is 0 whenever
    no stream is active, so an ACK never speaks of a finished stream.
    """

    def __init__(self, capacity: int, interval_us: int):
        self.capacity = capacity
        self.interval_us = interval_us
        self.reset()

    def reset(self) -> None:
        """Drop the stream (HALT, DISABLE, fault); the next stream starts at index 0."""
        self.epoch_us: int | None = None     # driver time of sample 0
        self.next_sample = 0                 # first index not held
        self.end_index: int | None = None    # one past the last sample, once known
        self.executed = 0                    # samples handed out by pop_due
        self.last: Sample | None = None      # the latest sample handed out
        self._held: deque[Sample] = deque()

    @property
    def active(self) -> bool:
        return self.epoch_us is not None

    @property
    def fill(self) -> int:
        return len(self._held)

    def time_of(self, index: int) -> int:
        return self.epoch_us + index * self.interval_us

    def offer(self, block: SetpointBlock, now_us: int) -> Result:
        """Store the block's new samples; the result goes into its ACK."""
        if block.replace:
            return self._replace(block, now_us)
        result = self._check(block, now_us)
        if result is not Result.OK:
            return result
        if self.epoch_us is None:
            self.epoch_us = block.start_time_us
        for k in range(self.next_sample - block.start_index, block.count):
            index = block.start_index + k
            final = block.end_of_stream and k == block.count - 1
            self._held.append(Sample(index, block.time_of(index), float(block.positions[k]),
                                     float(block.velocities[k]), float(block.accelerations[k]),
                                     final))
        self.next_sample = block.end_index
        if block.end_of_stream:
            self.end_index = block.end_index
        return Result.OK

    def _replace(self, block: SetpointBlock, now_us: int) -> Result:
        """Protocol 1.2 (section 7.6): the held samples from start_index on are dropped and the
        block's taken instead, the stream's end with them. A block whose first sample is due
        already (executing or executed) is TOO_LATE_TO_REPLACE: the past cannot be replaced."""
        result = self._check_replacement(block, now_us)
        if result is not Result.OK:
            return result
        while self._held and self._held[-1].index >= block.start_index:
            self._held.pop()
        self.next_sample, self.end_index = block.start_index, None
        for k in range(block.count):
            final = block.end_of_stream and k == block.count - 1
            self._held.append(Sample(block.start_index + k, block.time_of(block.start_index + k),
                                     float(block.positions[k]), float(block.velocities[k]),
                                     float(block.accelerations[k]), final))
        self.next_sample = block.end_index
        if block.end_of_stream:
            self.end_index = block.end_index
        return Result.OK

    def _check_replacement(self, block: SetpointBlock, now_us: int) -> Result:
        if block.problem() is not None:
            return Result.BAD_VALUE
        if block.interval_us != self.interval_us:
            return Result.BAD_TIMING
        if not self.active:
            return Result.TOO_LATE_TO_REPLACE   # the stream it would replace is over or dropped
        if block.start_time_us != self.time_of(block.start_index):
            return Result.BAD_TIMING
        if block.start_index > self.next_sample:
            return Result.SETPOINT_GAP
        if block.start_index < self.executed or block.start_time_us <= now_us:
            return Result.TOO_LATE_TO_REPLACE
        kept = sum(1 for sample in self._held if sample.index < block.start_index)
        if kept + block.count > self.capacity:
            return Result.BUFFER_FULL
        return Result.OK

    def _check(self, block: SetpointBlock, now_us: int) -> Result:
        if block.problem() is not None:
            return Result.BAD_VALUE
        if block.interval_us != self.interval_us:
            return Result.BAD_TIMING
        if self.epoch_us is not None and \
                block.start_time_us != self.time_of(block.start_index):
            return Result.BAD_TIMING
        if block.start_index > self.next_sample:
            return Result.SETPOINT_GAP
        new = block.end_index - self.next_sample
        if new <= 0:
            return Result.DUPLICATE
        if self.end_index is not None:
            return Result.BAD_VALUE   # samples after the end of the stream
        if block.time_of(self.next_sample) <= now_us:
            return Result.LATE
        if self.fill + new > self.capacity:
            return Result.BUFFER_FULL
        return Result.OK

    def pop_due(self, now_us: int) -> list[Sample]:
        """The held samples due by now_us, oldest first, removed from the buffer."""
        due = []
        while self._held and self._held[0].time_us <= now_us:
            due.append(self._held.popleft())
        if due:
            self.executed = due[-1].index + 1
            self.last = due[-1]
        if due and due[-1].final:
            last = self.last
            self.reset()
            self.last = last
        return due

    def gap(self, now_us: int) -> bool:
        """A sample is due that is not held: SETPOINT_GAP (the stream cannot continue)."""
        if not self.active or self._held:
            return False
        return self.time_of(self.next_sample) <= now_us


class PtyPair(NamedTuple):
    """A pseudo-terminal: the simulated driver uses master_fd, the host opens path."""
    master_fd: int
    slave_fd: int
    path: str

    def close(self) -> None:
        for fd in (self.master_fd, self.slave_fd):
            os.close(fd)


def write_all(fd: int, data: bytes) -> None:
    """os.write may take only part of the data when the pty buffer is nearly full."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def open_pty() -> PtyPair:
    """A raw pty pair. Keeping slave_fd open keeps the pair alive while the host reconnects,
    and raw mode from the start stops the line discipline echoing or translating bytes."""
    master_fd, slave_fd = os.openpty()
    tty.setraw(slave_fd)
    return PtyPair(master_fd, slave_fd, os.ttyname(slave_fd))
