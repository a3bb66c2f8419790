"""Host end of the driver link: sequencing, acknowledgement, retransmission, heartbeat, stats.

One Link per driver. The port is anything with pyserial's read(size)/write(data) (a
serial.Serial for hardware, the same class opened on a pty's path for the simulated driver).
A reader thread decodes incoming frames and runs the timers, so the methods called from a ROS
node never wait on the driver: commands return concurrent.futures.Future, telemetry batches
and events arrive in thread-safe queues. Rules: docs/driver-protocol.md sections 6 to 8.
"""
from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import deque
from concurrent.futures import Future, InvalidStateError
from dataclasses import dataclass, field, replace

import numpy as np
import serial

from motor_driver_bridge import framing
from motor_driver_bridge.protocol import (
    DRIVER_TO_HOST, HEADER, MAX_SETPOINTS, PROTOCOL_MAJOR, RETRYABLE, SEQ_WINDOW, SETPOINT_DTYPE,
    SETPOINT_HEAD, SUCCESS, Ack, ClearFaults, Configure, CurrentCommand, Disable, EmergencyStop, Enable,
    GetVersion, Halt, HeaderFlag, Heartbeat, MeasureResult, MeasureRL, Message, MessageDecoder,
    Result, SetpointBlock, SetTelemetry, State, Status, Telemetry, Version, to_wire)

LOG = logging.getLogger(__name__)

# Event kinds (Event.kind)
LINK_UP = "link_up"                  # first valid frame, or frames again after LINK_LOST
LINK_LOST = "link_lost"              # no valid frame for link_timeout_s, or the port closed (detail: why)
STATUS = "status"                    # detail: the Status message
DRIVER_FAULT = "driver_fault"        # detail: Fault bits newly set
SETPOINT_FAULT = "setpoint_fault"    # detail: (reason, start_index); the stream was halted


class LinkError(Exception):
    """The link could not do what was asked (closed, no handshake, stream dropped)."""


class CommandFailed(LinkError):
    def __init__(self, message: Message, result: int, detail: int = 0):
        name = Result(result).name if result in set(Result) else str(result)
        super().__init__(f"{type(message).__name__} nacked: {name} (detail {detail})")
        self.result, self.detail = result, detail


class DeadlineExpired(LinkError):
    """No acknowledgement (or reply) before the deadline."""


class VersionMismatch(LinkError):
    """The driver speaks another major protocol version."""


@dataclass(frozen=True)
class LinkSettings:
    retransmit_timeout_s: float = 0.05  # the least retransmit timeout (RetransmitTimer)
    retransmit_max_s: float = 0.4       # the most
    heartbeat_interval_s: float = 0.1
    link_timeout_s: float = 0.5       # no valid frame for this long: LINK_LOST
    command_timeout_s: float = 1.0    # a command not acknowledged by then fails
    measure_timeout_s: float = 30.0   # MEASURE_RESULT wait after the ACK
    poll_s: float = 0.005             # read timeout of the reader thread: timer resolution
    telemetry_queue: int = 1000       # batches; more are counted as telemetry_overflow


@dataclass(frozen=True)
class Event:
    kind: str
    time: float                       # host clock
    detail: object = None


@dataclass
class LinkStats:
    frames_sent: int = 0
    frames_received: int = 0
    bytes_received: int = 0
    retransmissions: int = 0
    duplicates: int = 0               # DUPLICATE results and acks of frames already settled
    drops: int = 0                    # driver frames missed: gaps in the driver's seq
    rejected: dict = field(default_factory=dict)  # bad frames by reason (framing.REJECT_REASONS)
    nacks: dict = field(default_factory=dict)     # Result name -> count
    deadline_misses: int = 0
    heartbeats_missed: int = 0
    port_errors: int = 0
    internal_errors: int = 0          # exceptions in the reader thread (logged): bugs
    telemetry_samples: int = 0
    telemetry_lost: int = 0           # gaps in the driver's telemetry sample counter
    telemetry_overflow: int = 0       # samples dropped because the queue was full
    latency_last_s: float = math.nan  # ACK round trip of frames sent once (Karn)
    latency_min_s: float = math.nan
    latency_max_s: float = math.nan
    latency_mean_s: float = math.nan
    latency_samples: int = 0
    buffer_fill: int = 0              # setpoint samples held by the driver, last reported
    buffer_capacity: int = 0
    next_sample: int = 0              # driver's first stream index not held
    driver_state: int = State.DISABLED
    driver_faults: int = 0

    @property
    def crc_errors(self) -> int:
        return self.rejected.get("crc", 0)

    def add_latency(self, rtt: float) -> None:
        n = self.latency_samples
        self.latency_last_s = rtt
        self.latency_min_s = rtt if n == 0 else min(self.latency_min_s, rtt)
        self.latency_max_s = rtt if n == 0 else max(self.latency_max_s, rtt)
        mean = 0.0 if n == 0 else self.latency_mean_s
        self.latency_mean_s = mean + (rtt - mean) / (n + 1)
        self.latency_samples = n + 1


class ClockSync:
    """Driver clock = host clock + offset, from ACK round trips (the driver stamps near the
    middle); the sample with the shortest round trip among the recent ones is trusted most."""

    def __init__(self, keep: int = 16):
        self._samples: deque[tuple[float, float]] = deque(maxlen=keep)

    @property
    def known(self) -> bool:
        return bool(self._samples)

    def add(self, sent: float, received: float, driver_time_us: int) -> None:
        self._samples.append((received - sent, driver_time_us * 1e-6 - (sent + received) / 2))

    def offset_s(self) -> float:
        if not self._samples:
            raise LinkError("driver clock unknown: no acknowledgement received yet")
        return min(self._samples)[1]


class RetransmitTimer:
    """The retransmit timeout from the measured round trips, as TCP's (RFC 6298): smoothed RTT
    plus four deviations, within [least, most]. A fixed timeout would resend every frame whose
    ACK a busy host or driver delays past it, and the duplicates load both ends further just
    when they are behind. Unlike TCP's, it does not double per attempt: a serial line has no
    congestion to back off from, and a setpoint block must get through before it is due."""

    def __init__(self, least_s: float, most_s: float):
        self.least_s, self.most_s = least_s, max(least_s, most_s)
        self.smoothed_s: float | None = None
        self.deviation_s = 0.0

    def add(self, rtt_s: float) -> None:
        """A round trip of a frame sent once (Karn: a retransmitted frame's ACK is ambiguous)."""
        if self.smoothed_s is None:
            self.smoothed_s, self.deviation_s = rtt_s, rtt_s / 2
            return
        self.deviation_s = 0.75 * self.deviation_s + 0.25 * abs(self.smoothed_s - rtt_s)
        self.smoothed_s = 0.875 * self.smoothed_s + 0.125 * rtt_s

    def timeout_s(self) -> float:
        """How long after its latest sending an unacknowledged frame is sent again."""
        if self.smoothed_s is None:
            return self.least_s
        return min(max(self.smoothed_s + 4 * self.deviation_s, self.least_s), self.most_s)


@dataclass
class _Pending:
    """A sequenced frame awaiting its ACK (or, for kind 'version', its VERSION reply)."""
    seq: int
    message: Message
    kind: str                    # command | version | measure | block | heartbeat
    future: Future | None
    deadline: float
    first_sent: float = 0.0
    last_sent: float = 0.0
    attempts: int = 0

    @property
    def retransmit(self) -> bool:
        return self.kind != "heartbeat"


def newer_or_same(seq: int, reference: int) -> bool:
    return (seq - reference) & 0xFFFF < 0x8000


class Link:
    def __init__(self, port, settings: LinkSettings = LinkSettings(), clock=time.monotonic,
                 owns_port: bool = False):
        self.port = port
        self.settings = settings
        self.clock = clock
        self.owns_port = owns_port
        self.telemetry: queue.Queue[Telemetry] = queue.Queue(settings.telemetry_queue)
        self.events: queue.Queue[Event] = queue.Queue()
        self.version: Version | None = None
        self._decoder = MessageDecoder(DRIVER_TO_HOST)
        self._lock = threading.RLock()
        self._write_lock = threading.Lock()
        self._stats = LinkStats(rejected=self._decoder.errors)
        self._sync = ClockSync()
        self._synced = threading.Event()
        self._retransmit = RetransmitTimer(settings.retransmit_timeout_s, settings.retransmit_max_s)
        self._seq = 1
        self._pending: dict[int, _Pending] = {}    # insertion order is seq order
        self._commands: deque[_Pending] = deque()  # waiting for the sequence window
        self._blocks: deque[_Pending] = deque()    # waiting for the window or driver buffer
        self._measurements: dict[int, _Pending] = {}
        self._stream_seq: int | None = None      # ACKs of this seq or newer speak of the stream
        self._stream_epoch_us: int | None = None
        self._stream_next = 0
        self._stream_ended = False
        self._driver_seq: int | None = None
        self._telemetry_next: int | None = None
        self._last_rx = -math.inf
        self._alive = False
        self._last_heartbeat = -math.inf
        self.port_closed: str | None = None       # why the port gave out (EOF, EIO), once it has
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="driver-link", daemon=True)

    @classmethod
    def open(cls, url: str, baudrate: int = 921600, settings: LinkSettings = LinkSettings(),
             **kwargs) -> Link:
        """A started link on a serial port or pty path (anything serial_for_url takes)."""
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=settings.poll_s,
                                     write_timeout=1.0)
        try:   # bytes left from before: a previous session's ACKs would answer this one's seqs
            port.reset_input_buffer()
        except (serial.SerialException, OSError):
            pass
        return cls(port, settings, owns_port=True, **kwargs).start()

    def start(self) -> Link:
        with self._write_lock:
            self.port.write(b"\x00")  # ends any partial frame the driver holds
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        with self._lock:
            for entry in [*self._pending.values(), *self._commands, *self._blocks,
                          *self._measurements.values()]:
                fail(entry.future, LinkError("link closed"))
            self._pending.clear()
            self._commands.clear()
            self._blocks.clear()
            self._measurements.clear()
        if self.owns_port:
            self.port.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- state ---------------------------------------------------------------------------

    @property
    def alive(self) -> bool:
        return self._alive

    def stats(self) -> LinkStats:
        """A snapshot of the counters."""
        with self._lock:
            return replace(self._stats, rejected=dict(self._stats.rejected),
                           nacks=dict(self._stats.nacks))

    def driver_time_us(self, host_time: float | None = None) -> int:
        """Driver clock (us) at a host clock time (default now)."""
        host_time = self.clock() if host_time is None else host_time
        with self._lock:
            return int(round((host_time + self._sync.offset_s()) * 1e6))

    def host_time(self, driver_time_us: int) -> float:
        with self._lock:
            return driver_time_us * 1e-6 - self._sync.offset_s()

    # ---- commands ------------------------------------------------------------------------

    def request_version(self) -> Future:
        """GET_VERSION: starts the session; the Future gives the Version (stop-and-wait)."""
        with self._lock:
            if self._commands or any(e.retransmit for e in self._pending.values()):
                raise LinkError("GET_VERSION must be the only command in flight")
            return self._submit(GetVersion(), "version")

    def handshake(self, timeout_s: float = 2.0) -> Version:
        """Blocking: the version handshake, then the first clock sample (a heartbeat's ACK if
        GET_VERSION needed a retransmission). Raises VersionMismatch, DeadlineExpired."""
        version = self.request_version().result(timeout_s)
        if not self._synced.wait(timeout_s):
            raise DeadlineExpired("no ACK to synchronise the driver clock")
        return version

    def send(self, message: Message) -> Future:
        """Any command but SETPOINTS; the Future gives the Ack or raises CommandFailed."""
        if isinstance(message, (SetpointBlock, GetVersion, MeasureRL)):
            raise LinkError(f"use the dedicated method for {type(message).__name__}")
        with self._lock:
            self._require_session()
            if isinstance(message, (Halt, Disable)):
                self._drop_stream(LinkError(f"stream dropped by {type(message).__name__}"))
            return self._submit(message, "command")

    def configure(self, config: Configure) -> Future:
        bad = config.problem()
        if bad is not None:
            raise ValueError(f"Configure.{bad} is invalid")
        return self.send(config)

    def enable(self) -> Future:
        return self.send(Enable())

    def disable(self) -> Future:
        return self.send(Disable())

    def halt(self) -> Future:
        return self.send(Halt())

    def emergency_stop(self) -> Future:
        """ESTOP (protocol 1.2): the stream is dropped and the frame goes out ahead of every
        queued command (executed twice it does the same, so the sequence window need not wait)."""
        with self._lock:
            self._require_session()
            self._drop_stream(LinkError("stream dropped by an emergency stop"))
            now = self.clock()
            entry = _Pending(0, EmergencyStop(), "command", Future(), now + self.settings.command_timeout_s)
            self._transmit_new(entry, now)
            return entry.future

    def clear_faults(self) -> Future:
        return self.send(ClearFaults())

    def set_telemetry(self, interval_us: int, batch: int) -> Future:
        return self.send(SetTelemetry(interval_us, batch))

    def command_current(self, iq_a: float, duration_s: float, id_a: float = 0.0) -> Future:
        return self.send(CurrentCommand(iq_a, id_a, int(round(duration_s * 1e6))))

    def measure_rl(self, request: MeasureRL) -> Future:
        """The Future gives the MeasureResult (it fails on a nack or no result in time)."""
        with self._lock:
            self._require_session()
            return self._submit(request, "measure")

    def send_setpoints(self, start_index: int, start_time_us: int, interval_us: int,
                       positions, velocities, accelerations,
                       end_of_stream: bool = False, replace: bool = False) -> list[Future]:
        """Queue samples start_index.. of the stream (sample k due at start_time_us +
        (k - start_index) * interval_us, driver clock), split into blocks. Each block's Future
        gives the driver's next_sample when the block was confirmed held (by its own ACK or a
        later one); a block not confirmed before its first sample is due is a SETPOINT_FAULT
        event (the link then halts the driver) and fails its Future and all later ones.

        replace (protocol 1.2): these samples replace everything sent from start_index on (at
        most the stream's next index, after the sample the driver executes now); blocks not yet
        confirmed that lie wholly after start_index are withdrawn, never retransmitted."""
        columns = [np.asarray(c, dtype=np.float64).ravel()
                   for c in (positions, velocities, accelerations)]
        if len({len(c) for c in columns}) != 1:
            raise ValueError("positions, velocities and accelerations differ in length")
        with self._lock:
            self._require_session()
            self._sync.offset_s()    # raises LinkError while the driver clock is unknown
            blocks = self._split(start_index, start_time_us, interval_us, columns, end_of_stream, replace)
            if replace:
                self._start_replacement(start_index, start_time_us, interval_us)
            else:
                self._check_continuation(start_index, start_time_us, interval_us)
            futures = [self._queue_block(block) for block in blocks]
            self._stream_next = start_index + len(columns[0])
            self._stream_ended = end_of_stream
            self._send_queued(self.clock())
        return futures

    def _split(self, start_index: int, start_time_us: int, interval_us: int, columns,
               end_of_stream: bool, replace: bool = False) -> list[SetpointBlock]:
        """Blocks of at most block_samples; refuses values the driver would nack. Of a
        replacement only the first block replaces: the others continue it."""
        size, total = self.block_samples, len(columns[0])
        blocks = []
        for first in range(0, total, size):
            part = slice(first, first + size)
            blocks.append(SetpointBlock(
                start_index + first, start_time_us + first * interval_us, interval_us,
                *(c[part] for c in columns), end_of_stream and first + size >= total,
                replace and first == 0))
            bad = blocks[-1].problem()
            if bad is not None:
                raise ValueError(f"setpoints: {bad} invalid near sample {start_index + first}")
        return blocks

    def _check_continuation(self, start_index: int, start_time_us: int, interval_us: int):
        """Samples leave contiguous and in order: anything else is refused before it is sent.
        A new stream starts at index 0 once the driver has finished the previous one or the
        previous one was dropped (HALT, DISABLE, a stream fault)."""
        if start_index == 0:
            if self._stream_running():
                raise LinkError("the previous stream is still running; end or halt it first")
            self._stream_epoch_us = start_time_us
            self._stream_seq = None
            self._stream_next, self._stream_ended = 0, False
            self._stats.next_sample = 0
        elif self._stream_epoch_us is None or self._stream_ended:
            raise LinkError("no stream to continue: a stream starts at index 0")
        elif start_index != self._stream_next:
            raise LinkError(f"the stream continues at index {self._stream_next}, "
                            f"not {start_index}")
        elif start_time_us != self._stream_epoch_us + start_index * interval_us:
            raise LinkError("start_time_us disagrees with the stream's first sample time")

    def _start_replacement(self, start_index: int, start_time_us: int, interval_us: int) -> None:
        """Withdraw what the replacement supersedes; ACKs of frames sent before it no longer
        speak of the stream (their next_sample counts replaced samples)."""
        if self._stream_epoch_us is None:
            raise LinkError("no stream to replace samples of")
        if not 0 <= start_index <= self._stream_next:
            raise LinkError(f"a replacement starts at or before the stream's next index {self._stream_next}, "
                            f"not at {start_index}")
        if start_time_us != self._stream_epoch_us + start_index * interval_us:
            raise LinkError("start_time_us disagrees with the stream's first sample time")
        if start_time_us <= self.driver_time_us():
            raise LinkError(f"sample {start_index} is due already: it cannot be replaced")
        if self._replacing():
            raise LinkError("the previous replacement is not acknowledged yet")
        error = LinkError(f"replaced from sample {start_index}")
        for entry in [e for e in self._pending.values() if e.kind == "block"]:
            if entry.message.start_index >= start_index:
                del self._pending[entry.seq]
                fail(entry.future, error)
        for entry in [e for e in self._blocks if e.message.start_index >= start_index]:
            self._blocks.remove(entry)
            fail(entry.future, error)
        self._stream_seq = None
        self._stats.next_sample = min(self._stats.next_sample, start_index)

    def _stream_running(self) -> bool:
        if self._stream_epoch_us is None:
            return False
        sending = self._blocks or any(e.kind == "block" for e in self._pending.values())
        return not self._stream_ended or sending or self._stats.driver_state == State.STREAMING

    @property
    def block_samples(self) -> int:
        """Samples per SETPOINTS block: as many as the driver's max_frame allows."""
        room = self.version.max_frame - HEADER.size - SETPOINT_HEAD.size - framing.CRC_SIZE
        return max(1, min(MAX_SETPOINTS, room // SETPOINT_DTYPE.itemsize))

    @property
    def next_sample(self) -> int:
        """The driver's acknowledged stream position: samples below it are held or done."""
        return self._stats.next_sample

    # ---- sending -------------------------------------------------------------------------

    def _require_session(self) -> None:
        if self.version is None:
            raise LinkError("no version handshake yet")

    def _submit(self, message: Message, kind: str) -> Future:
        now = self.clock()
        timeout = self.settings.command_timeout_s
        entry = _Pending(0, message, kind, Future(), now + timeout)
        if self._window_open() and not self._commands:
            self._transmit_new(entry, now)
        else:
            self._commands.append(entry)
        return entry.future

    def _queue_block(self, block: SetpointBlock) -> Future:
        deadline = self.host_time(block.start_time_us)
        entry = _Pending(0, block, "block", Future(), deadline)
        self._blocks.append(entry)
        return entry.future

    def _window_open(self) -> bool:
        """A new seq keeps every retransmittable frame within the driver's duplicate window."""
        oldest = next((e.seq for e in self._pending.values() if e.retransmit), None)
        return oldest is None or (self._seq - oldest) & 0xFFFF < SEQ_WINDOW

    def _transmit_new(self, entry: _Pending, now: float) -> None:
        entry.seq = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        self._pending[entry.seq] = entry
        if entry.kind == "block" and self._stream_seq is None:
            self._stream_seq = entry.seq
        entry.first_sent = now
        self._transmit(entry, now)

    def _transmit(self, entry: _Pending, now: float) -> None:
        flags = HeaderFlag.RETRANSMIT if entry.attempts else 0
        if entry.attempts:
            self._stats.retransmissions += 1
        entry.attempts += 1
        entry.last_sent = now
        self._write(to_wire(entry.message, entry.seq, 0, flags))

    def _write(self, wire: bytes) -> None:
        with self._write_lock:
            try:
                self.port.write(wire)
            except (serial.SerialException, OSError):
                self._stats.port_errors += 1
                return
        self._stats.frames_sent += 1

    def _send_queued(self, now: float) -> None:
        while self._commands and self._window_open():
            self._transmit_new(self._commands.popleft(), now)
        while (self._blocks and self._window_open() and self._room_for(self._blocks[0], now)
               and not self._replacing()):
            self._transmit_new(self._blocks.popleft(), now)

    def _replacing(self) -> bool:
        """A replacement block is in flight: until its own ACK, the blocks after it wait and no
        ACK's next_sample confirms anything (the driver may not have replaced yet, and then its
        next_sample counts the samples the replacement drops)."""
        return any(e.kind == "block" and e.message.replace for e in self._pending.values())

    def _room_for(self, entry: _Pending, now: float) -> bool:
        """Whether the driver's buffer can take the block, counting the samples it executed
        since the stream epoch on the (synchronised) driver clock."""
        if not self._sync.known:
            return False
        capacity = self.version.setpoint_capacity
        block = entry.message
        due = math.floor((self.driver_time_us(now) - self._stream_epoch_us) / block.interval_us)
        return block.end_index - max(due + 1, 0) <= capacity

    # ---- the reader thread ---------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.port.read(getattr(self.port, "in_waiting", 0) or 1)
            except (serial.SerialException, OSError) as error:
                self._port_gone(error)
                return
            now = self.clock()
            with self._lock:
                try:
                    if data:
                        self._receive(data, now)
                    self._service(now)
                except Exception:   # a dead reader thread would leave the node blind
                    self._stats.internal_errors += 1
                    LOG.exception("driver link: error while handling driver frames")

    def _port_gone(self, error: Exception) -> None:
        """A read that fails (EIO of a pty whose other end closed, EOF of an unplugged USB
        port) will not succeed again: the link is lost now, not after link_timeout_s, and the
        reader stops. The caller opens the port anew if it comes back."""
        now = self.clock()
        with self._lock:
            self._stats.port_errors += 1
            self.port_closed = f"port closed: {error}"
            self._alive = False
            self.events.put(Event(LINK_LOST, now, self.port_closed))

    def _receive(self, data: bytes, now: float) -> None:
        self._stats.bytes_received += len(data)
        for frame in self._decoder.feed(data):
            if frame.message is None:
                continue
            self._stats.frames_received += 1
            self._last_rx = now
            self._count_driver_seq(frame.seq)
            handler = self._HANDLERS[type(frame.message)]
            handler(self, frame.ack, frame.message, now)

    def _count_driver_seq(self, seq: int) -> None:
        if self._driver_seq is not None:
            gap = (seq - self._driver_seq) & 0xFFFF
            if gap < 0x8000:     # otherwise older: a restarted driver
                self._stats.drops += gap
        self._driver_seq = (seq + 1) & 0xFFFF

    def _on_ack(self, seq: int, ack: Ack, now: float) -> None:
        self._note_driver(ack.state, ack.faults, ack.buffer_fill, now)
        entry = self._pending.get(seq)
        if entry is None:
            self._stats.duplicates += 1
        else:
            if entry.attempts == 1:
                self._stats.add_latency(now - entry.first_sent)
                self._retransmit.add(now - entry.first_sent)
                self._sync.add(entry.first_sent, now, ack.driver_time_us)
                self._synced.set()
            self._settle(entry, ack, now)
        self._confirm_blocks(seq, ack)

    def _settle(self, entry: _Pending, ack: Ack, now: float) -> None:
        if ack.result == Result.DUPLICATE:
            self._stats.duplicates += 1
        if ack.result not in SUCCESS:
            name = Result(ack.result).name if ack.result in set(Result) else str(ack.result)
            self._stats.nacks[name] = self._stats.nacks.get(name, 0) + 1
        if entry.kind == "version" and ack.result in SUCCESS:
            return   # settled by the VERSION reply
        if entry.kind == "block" and ack.result in RETRYABLE:
            self._repair(entry, ack)
            return
        del self._pending[entry.seq]
        if ack.result not in SUCCESS:
            fail(entry.future, CommandFailed(entry.message, ack.result, ack.detail))
            if entry.kind == "block":
                self._setpoint_fault(f"nacked {Result(ack.result).name}", entry.message, now)
        elif entry.kind == "measure":
            entry.deadline = now + self.settings.measure_timeout_s
            self._measurements[entry.seq] = entry
        elif entry.kind == "block":
            if entry.message.replace:    # from here on next_sample speaks of the replaced stream
                self._stream_seq = self._seq
                self._stats.next_sample = ack.next_sample
            settle(entry.future, ack.next_sample)
        elif entry.future is not None:
            settle(entry.future, ack)

    def _repair(self, entry: _Pending, ack: Ack) -> None:
        """SETPOINT_GAP: the driver dropped everything after the gap. If the block holding
        next_sample went out before the nacked one, it was lost: go back and resend it and all
        pending blocks after it, in order. Nacks of frames sent together with it prove
        nothing; those blocks wait for their retransmit timer."""
        if ack.result != Result.SETPOINT_GAP:
            return
        behind = [e for e in self._pending.values()
                  if e.kind == "block" and e.message.end_index > ack.next_sample]
        if not behind or behind[0].last_sent >= entry.last_sent:
            return
        now = self.clock()
        for pending in behind:
            self._transmit(pending, now)

    def _confirm_blocks(self, seq: int, ack: Ack) -> None:
        """Cumulative: next_sample covers every block below it, if the ACK answers a frame sent
        after this stream began or was last replaced (earlier ACKs speak of older samples)."""
        if self._stream_seq is None or not newer_or_same(seq, self._stream_seq) or self._replacing():
            return
        self._advance_stream_seq()
        self._stats.next_sample = max(self._stats.next_sample, ack.next_sample)   # from the start of a replacement on
        for entry in [e for e in self._pending.values() if e.kind == "block"]:
            if entry.message.end_index <= ack.next_sample:
                del self._pending[entry.seq]
                settle(entry.future, ack.next_sample)

    def _advance_stream_seq(self) -> None:
        """Move the reference up to the oldest frame in flight (ACKs of older ones no longer
        matter), so that it never falls half the sequence space behind."""
        oldest = next(iter(self._pending), self._seq)
        if newer_or_same(oldest, self._stream_seq):
            self._stream_seq = oldest

    def _on_version(self, seq: int, version: Version, now: float) -> None:
        entry = self._pending.get(seq)
        if entry is None or entry.kind != "version":
            return
        del self._pending[seq]
        if version.protocol_major != PROTOCOL_MAJOR:
            fail(entry.future, VersionMismatch(
                f"driver protocol {version.protocol_major}.{version.protocol_minor}, "
                f"host {PROTOCOL_MAJOR}.x"))
            return
        self.version = version
        self._stats.buffer_capacity = version.setpoint_capacity
        settle(entry.future, version)

    def _on_telemetry(self, seq: int, batch: Telemetry, now: float) -> None:
        if self._telemetry_next is not None:
            gap = (batch.first_sample - self._telemetry_next) & 0xFFFFFFFF
            if gap < 0x80000000:
                self._stats.telemetry_lost += gap
        self._telemetry_next = (batch.first_sample + batch.count) & 0xFFFFFFFF
        self._stats.telemetry_samples += batch.count
        try:
            self.telemetry.put_nowait(batch)
        except queue.Full:
            self._stats.telemetry_overflow += batch.count

    def _on_status(self, seq: int, status: Status, now: float) -> None:
        self.events.put(Event(STATUS, now, status))
        self._note_driver(status.state, status.faults, status.buffer_fill, now)

    def _on_measure_result(self, seq: int, result: MeasureResult, now: float) -> None:
        entry = self._measurements.pop(seq, None)
        if entry is None and getattr(self._pending.get(seq), "kind", None) == "measure":
            entry = self._pending.pop(seq)   # its ACK was lost; the result says it all
        if entry is not None:
            settle(entry.future, result)

    _HANDLERS = {Ack: _on_ack, Version: _on_version, Telemetry: _on_telemetry,
                 Status: _on_status, MeasureResult: _on_measure_result}

    def _note_driver(self, state: int, faults: int, buffer_fill: int, now: float) -> None:
        new = faults & ~self._stats.driver_faults
        self._stats.driver_state, self._stats.driver_faults = state, faults
        self._stats.buffer_fill = buffer_fill
        if new:
            self.events.put(Event(DRIVER_FAULT, now, new))

    # ---- timers --------------------------------------------------------------------------

    def _service(self, now: float) -> None:
        self._check_alive(now)
        timeout = self._retransmit.timeout_s()
        for entry in list(self._pending.values()):
            if entry.seq not in self._pending:
                continue   # settled by a fault handled earlier in this pass
            if now >= entry.deadline:
                self._expire(entry, now)
            elif entry.retransmit and now - entry.last_sent >= timeout:
                self._transmit(entry, now)
        for seq, entry in list(self._measurements.items()):
            if now >= entry.deadline:
                del self._measurements[seq]
                fail(entry.future, DeadlineExpired("no MEASURE_RESULT in time"))
        if self._blocks and now >= self._blocks[0].deadline:
            self._setpoint_fault("not sent before due", self._blocks[0].message, now)
        self._heartbeat(now)
        self._send_queued(now)

    def _expire(self, entry: _Pending, now: float) -> None:
        del self._pending[entry.seq]
        if entry.kind == "heartbeat":
            self._stats.heartbeats_missed += 1
            return
        self._stats.deadline_misses += 1
        fail(entry.future, DeadlineExpired(f"{type(entry.message).__name__} seq {entry.seq}"))
        if entry.kind == "block":
            self._setpoint_fault("not acknowledged before due", entry.message, now)

    def _heartbeat(self, now: float) -> None:
        if self.version is None or now - self._last_heartbeat < self.settings.heartbeat_interval_s:
            return
        if self._window_open():
            self._last_heartbeat = now
            entry = _Pending(0, Heartbeat(), "heartbeat", None, now + self.settings.link_timeout_s)
            self._transmit_new(entry, now)

    def _check_alive(self, now: float) -> None:
        alive = now - self._last_rx < self.settings.link_timeout_s and self.port_closed is None
        if alive != self._alive:
            self._alive = alive
            self.events.put(Event(LINK_UP if alive else LINK_LOST, now))

    def _setpoint_fault(self, reason: str, block: SetpointBlock, now: float) -> None:
        """A gap the link cannot repair in time: report it, drop the stream, halt the driver."""
        self.events.put(Event(SETPOINT_FAULT, now, (reason, block.start_index)))
        self._drop_stream(LinkError(f"setpoint stream failed: {reason}"))
        self._submit(Halt(), "command")

    def _drop_stream(self, error: LinkError) -> None:
        for entry in [e for e in self._pending.values() if e.kind == "block"]:
            del self._pending[entry.seq]
            fail(entry.future, error)
        while self._blocks:
            fail(self._blocks.popleft().future, error)
        self._stream_seq = None
        self._stream_epoch_us = None


def settle(future: Future | None, value) -> None:
    """Resolve a Future unless the caller cancelled it."""
    try:
        if future is not None and not future.done():
            future.set_result(value)
    except InvalidStateError:
        pass


def fail(future: Future | None, error: Exception) -> None:
    try:
        if future is not None and not future.done():
            future.set_exception(error)
    except InvalidStateError:
        pass
