"""One driver's host side, without ROS: connect, configure, stream a job's setpoints, watch for
faults, reconnect. driver_bridge_node.py wraps it; the tests drive it directly.

poll() runs everything that is not a reaction to a setpoint chunk: opening the port, the
set-up sequence (GET_VERSION, DISABLE, CLEAR_FAULTS, CONFIGURE, ENABLE, one command after the
other, each waiting for its ACK), the link's events, and the telemetry. Nothing here blocks.

Chunks come with start times on the schedule clock (ROS time in the node) and are mapped to the
driver clock once per stream: sample 0 at link.driver_time_us(its host time); every later sample
by its index, so the samples stay on one grid whatever the clock estimates do afterwards.
A chunk that would not continue the stream exactly (a missing chunk, a hole in time, another
interval), one that comes too late to be repaired by retransmission (less than min_lead_s
before it is due), a link that is lost and a driver fault are faults: reported once with the
job they hit (FaultReport), the job's remaining chunks are ignored and the driver is left in
its safe state (the link halts it; a faulted driver holds, then disables, by itself; a
gravity-loaded one holds until it is released). Then the bridge stays out of service until an
operator acknowledges the fault (reset(): the driver is set up again, reconnecting if the link
was lost; a holding gravity-loaded driver keeps its hold through it); release_hold() lets a
held driver go. estop() stops the driver at once (ESTOP) and only a reset brings it back.
A chunk with replace set supersedes everything sent from its start time on (protocol 1.2):
the planner's stop along the path.
"""
from __future__ import annotations

import logging
import math
import time
from collections import deque
from concurrent.futures import Future
import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np
import serial

from motor_driver_bridge import link as link_events
from motor_driver_bridge.link import Link, LinkError, LinkSettings, LinkStats
from motor_driver_bridge.link import fail, settle
from motor_driver_bridge.protocol import (Configure, Fault, MeasureRL, Phase, State, Status, StatusReason,
                                          Telemetry, configure_unsupported)

# Driver states in which a HOLD_ON_FAULT driver is powered and holding (or about to hold): its
# set-up must not DISABLE it, or gravity would move the axis.
POWERED = frozenset({State.IDLE, State.STREAMING, State.STOPPING, State.HOLDING})

LOG = logging.getLogger(__name__)

DISCONNECTED = "disconnected"   # no port, or waiting to open it again
CONNECTING = "connecting"       # port open, set-up sequence running
READY = "ready"                 # enabled: accepts setpoints
FAULTED = "faulted"             # a fault was reported; out of service until reset()
CHARACTERISING = "characterising"   # direct current or R/L measurement; set up again afterwards

STATUS_HISTORY = 100            # the driver's recent STATUS reports, for diagnostics and tests
MEASURE_STEP_CYCLES = 20        # +-V step pairs of the inductance measurement
# Counters of LinkStats that add up over the links of successive connections.
COUNTERS = ("frames_sent", "frames_received", "bytes_received", "retransmissions", "duplicates", "drops",
            "deadline_misses", "heartbeats_missed", "port_errors", "internal_errors", "telemetry_samples",
            "telemetry_lost", "telemetry_overflow")


@dataclass(frozen=True)
class BridgeSettings:
    motor: str
    baud: int = 921600
    min_lead_s: float = 0.1            # a chunk due sooner cannot be repaired in time: fault
    start_tolerance_rad: float = 0.2   # a stream starting farther from the rotor would be a step: fault
    reconnect_period_s: float = 0.5
    holds_on_fault: bool = False       # gravity-loaded: never disabled but by release_hold()
    link: LinkSettings = LinkSettings(retransmit_timeout_s=0.03, heartbeat_interval_s=0.05,
                                      link_timeout_s=0.5)


@dataclass(frozen=True)
class Chunk:
    """This motor's column of one SetpointChunk."""
    job_id: str
    sequence: int
    start_time_s: float              # schedule clock (ROS time in the node)
    interval_s: float
    positions: np.ndarray            # rad
    velocities: np.ndarray           # rad/s
    accelerations: np.ndarray        # rad/s^2
    end_of_job: bool = False
    replace: bool = False            # supersedes every sample sent from start_time_s on


@dataclass(frozen=True)
class FaultReport:
    motor: str
    job_id: str                      # the job it hit ('' when none was streaming)
    reason: str
    time_s: float                    # host clock
    recovered: bool = False          # a recovery notice: the driver is ready again
    driver_faults: int = 0


RECENT_SAMPLES = 4096   # what a stream remembers of what it sent: more than the drivers buffer


@dataclass
class _Stream:
    job_id: str
    epoch_us: int                    # driver time of sample 0
    start_time_s: float              # schedule time of sample 0
    interval_us: int
    next_index: int = 0
    next_sequence: int = 0
    ended: bool = False
    recent: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))   # last samples sent, rad
    recent_start: int = 0            # the stream index of recent[0]

    def keep_sent(self, index: int, positions: np.ndarray) -> None:
        """Remember what was sent from index on (a replacement drops what follows it)."""
        kept = self.recent[:max(0, index - self.recent_start)]
        self.recent = np.concatenate([kept, np.asarray(positions, dtype=float)])[-RECENT_SAMPLES:]
        self.recent_start = index + len(positions) - len(self.recent)

    def sent_at(self, index: int) -> float | None:
        k = index - self.recent_start
        return float(self.recent[k]) if 0 <= k < len(self.recent) else None


def fault_names(bits: int) -> str:
    return "|".join(f.name for f in Fault if bits & f) or "none"


class DriverBridge:
    def __init__(self, settings: BridgeSettings, configure: Configure, port: Callable[[], str | None],
                 clock=time.monotonic):
        """port() gives the port to open, or None while there is none (sim mode waits for the
        simulated machine to publish it)."""
        self.settings = settings
        self.configure = configure
        self.port = port
        self.clock = clock
        self.link: Link | None = None
        self.state = DISCONNECTED
        self.reports: deque[FaultReport] = deque()
        self.faults_reported = 0
        self.connections = 0
        self.port_name = ""
        self.stream: _Stream | None = None
        self._aborted: set[str] = set()
        self._setup: deque[tuple[str, Callable[[], Future]]] = deque()
        self._pending: tuple[str, Future] | None = None    # the set-up step waiting for its ACK
        self._retry_at = -math.inf
        self._recovering = False
        self._episode_job = ""
        self._totals = {name: 0 for name in COUNTERS}
        self._rejected_total = 0
        self._crc_total = 0
        self._cleared = 0                       # faults found latched while setting up
        self._clearing = True                   # until CLEAR_FAULTS is answered
        self.statuses: deque[Status] = deque(maxlen=STATUS_HISTORY)
        self.acknowledged = False               # reset() asked for: clear what the set-up finds
        self.estopped = False                   # an emergency stop since the last reset
        self._known_faults = 0                  # driver fault bits reported already (until ready)
        self.refused_chunks = 0                 # chunks of stopped or aborted jobs not streamed
        self.late_replacements = 0              # replacing chunks that lost their late first samples
        self.min_lead_s = math.inf
        self.position: float | None = None      # the rotor's latest observed position, rad
        self._current_until: float | None = None   # host time a direct current command ends
        self._measurement: Future | None = None
        self._mapping: tuple[int, float] | None = None    # (driver us, schedule s) of the last stream

    # ---- polling -------------------------------------------------------------------------

    def poll(self) -> list[Telemetry]:
        """Connect, set up, follow the link's events; the telemetry batches that arrived."""
        now = self.clock()
        if self.link is None and self.state != FAULTED:
            self._open(now)
        if self.link is not None:
            self._handle_events(now)
        if self.link is not None:
            self._run_setup(now)
            self._follow_stream(now)
        return self._drain_telemetry()

    def _open(self, now: float) -> None:
        if now < self._retry_at:
            return
        self._retry_at = now + self.settings.reconnect_period_s
        url = self.port()
        if not url:
            return
        try:
            self.link = Link.open(url, self.settings.baud, self.settings.link)
        except (serial.SerialException, OSError, ValueError) as error:
            LOG.debug("%s: cannot open %s: %s", self.settings.motor, url, error)
            return
        self.port_name = url
        self.state = CONNECTING
        self._pending = None
        self._clearing = True
        self._setup = deque([("version", self.link.request_version)])

    def _run_setup(self, now: float) -> None:
        """One command of the set-up sequence at a time, each after the previous one's ACK."""
        if self.state == CHARACTERISING:
            self._follow_characterisation(now)
        if self.state == CHARACTERISING and now >= self._retry_at:
            self._restart_setup()
        if self.state != CONNECTING:
            return
        if self._pending is not None:
            step, future = self._pending
            if not future.done():
                return
            self._pending = None
            if future.exception() is not None:
                self._setup_failed(future.exception(), now)
                return
            if step == "clear_faults":
                self._clearing = False
            if step == "version" and not self._after_version(now):
                return
        if self._setup:
            step, command = self._setup.popleft()
            try:
                self._pending = (step, command())
            except LinkError as error:
                self._setup_failed(error, now)
        elif self._clock_known():
            self._become_ready(now)

    def _after_version(self, now: float) -> bool:
        """After the handshake: a driver found with faults latched is a fault to acknowledge
        (unless reset() asked for this set-up); else arm it. False: the set-up stops here.
        The faults come from the link's figures (its GET_VERSION ACK came before VERSION), not
        from the events, which this poll may not have read yet."""
        found = self.link.stats().driver_faults & ~Fault.NOT_CONFIGURED
        if found and not self.acknowledged:
            self._cleared = 0
            self._known_faults |= found
            self._fault(f"driver found faulted ({fault_names(found)}) on {self.port_name}", now, found,
                        halted=True)
            return False
        self._setup.extend(self._arming())
        return True

    def _restart_setup(self) -> None:
        self.state = CONNECTING
        self._pending = None
        self._current_until = self._measurement = None
        self._setup = deque(self._arming())

    def _arming(self) -> list[tuple[str, Callable[[], Future]]]:
        """DISABLE (CONFIGURE needs it), CLEAR_FAULTS, CONFIGURE, ENABLE. A gravity-loaded
        driver that is powered and configured keeps its configuration and its hold: HALT (ends
        a stream left running), CLEAR_FAULTS (HOLDING goes IDLE on the held position), ENABLE."""
        self._clearing = True
        stats = self.link.stats()
        keep = (self.settings.holds_on_fault and stats.driver_state in POWERED
                and not stats.driver_faults & Fault.NOT_CONFIGURED)
        if keep:
            return [("halt", self.link.halt), ("clear_faults", self.link.clear_faults), ("enable", self.link.enable)]
        return [("disable", self.link.disable), ("clear_faults", self.link.clear_faults),
                ("configure", self._send_configure), ("enable", self.link.enable)]

    def _send_configure(self) -> Future:
        """CONFIGURE, unless the driver's protocol version would ignore part of it (a 1.0
        driver knows no control_flags): then the set-up fails with the reason."""
        version = self.link.version
        problem = configure_unsupported(self.configure, version.protocol_minor) if version is not None else None
        if problem is not None:
            raise LinkError(problem)
        return self.link.configure(self.configure)

    def _setup_failed(self, error: BaseException, now: float) -> None:
        """A handshake nobody answers: try the port again later. A driver that answers but
        refuses (a fault whose cause persists): report it and try again later."""
        if self.link.version is None:
            self._close_link()
            return
        self._fault(f"set-up failed: {error}", now)

    def _clock_known(self) -> bool:
        try:
            self.link.driver_time_us()
        except LinkError:
            return False
        return True

    def _become_ready(self, now: float) -> None:
        self.state = READY
        self.connections += 1
        cleared = f" (cleared {fault_names(self._cleared)})" if self._cleared else ""
        self._cleared = 0
        self.acknowledged = False
        self._known_faults = 0
        if self._recovering:
            self._recovering = False
            self._report(FaultReport(self.settings.motor, "", f"ready again after a reset on {self.port_name}{cleared}",
                                     now, recovered=True))

    # ---- events --------------------------------------------------------------------------

    def _handle_events(self, now: float) -> None:
        while self.link is not None and not self.link.events.empty():
            event = self.link.events.get_nowait()
            if event.kind == link_events.LINK_LOST:
                why = event.detail or f"no frame from the driver for {self.settings.link.link_timeout_s:g} s"
                self._fault(f"link lost: {why}", now)
                self._close_link()
            elif event.kind == link_events.DRIVER_FAULT:
                self._on_driver_fault(int(event.detail) & ~Fault.NOT_CONFIGURED, now)
            elif event.kind == link_events.SETPOINT_FAULT:
                reason, index = event.detail
                self._fault(f"setpoint stream broken at sample {index}: {reason}", now, halted=True)
            elif event.kind == link_events.STATUS:
                self._on_status(event.detail)

    def _on_driver_fault(self, bits: int, now: float) -> None:
        """Until CLEAR_FAULTS is answered, latched faults are what the set-up clears (a
        reconnect finds the watchdog's, already reported as the lost link); later, a fault is a
        fault."""
        bits &= ~self._known_faults           # the emergency stop, or found at set-up: reported
        if not bits:
            return
        if self.state == CONNECTING and self._clearing:
            self._cleared |= bits
        else:
            line = " (held by the fault line: another driver of the machine faulted)" if bits & Fault.FAULT_LINE else ""
            self._fault(f"driver fault {fault_names(bits)}{line}", now, bits)

    def _follow_stream(self, now: float) -> None:
        """The stream is over once its last sample is past due and the driver no longer
        streams (in case its STATUS STREAM_END was lost on the line)."""
        stream = self.stream
        if stream is None or not stream.ended or not self._clock_known():
            return
        last_due = self.link.host_time(stream.epoch_us + (stream.next_index - 1) * stream.interval_us)
        if now > last_due and self.link.stats().driver_state != State.STREAMING:
            self.stream = None

    def _on_status(self, status: Status) -> None:
        self.statuses.append(status)
        if status.reason == StatusReason.STREAM_END and self.stream is not None and self.stream.ended:
            self.stream = None

    def _fault(self, reason: str, now: float, driver_faults: int = 0, halted: bool = False,
               job: str | None = None) -> None:
        """Report, for the job it hits (the one streaming; a fault that follows another before
        the recovery hits the same job); that job's remaining chunks will be ignored. The link
        halts the driver on a stream fault; otherwise halt it here, if it can hear."""
        if job is None:
            job = self.stream.job_id if self.stream is not None else ""
        if self.state == FAULTED:
            job = job or self._episode_job
        else:
            self._episode_job = job
        if job:
            self._aborted.add(job)
        self.stream = None
        if not halted and self.link is not None and self.link.version is not None and self.link.alive:
            self._send_quietly(self.link.halt)
        self._report(FaultReport(self.settings.motor, job, reason, now, driver_faults=driver_faults))
        self.state = FAULTED
        self._recovering = True
        self._setup.clear()
        self._pending = None

    def _report(self, report: FaultReport) -> None:
        if not report.recovered:
            self.faults_reported += 1
            LOG.error("%s: %s%s", report.motor, report.reason, f" (job {report.job_id})" if report.job_id else "")
        self.reports.append(report)

    def _close_link(self) -> None:
        link, self.link = self.link, None
        if link is None:
            return
        stats = link.stats()
        for name in COUNTERS:
            self._totals[name] += getattr(stats, name)
        self._rejected_total += sum(stats.rejected.values())
        self._crc_total += stats.crc_errors
        link.close()
        if self.state != FAULTED:
            self.state = DISCONNECTED
        self._pending = None
        self._setup.clear()

    @staticmethod
    def _send_quietly(command: Callable[[], Future]) -> None:
        try:
            command()
        except LinkError:
            pass

    def _drain_telemetry(self) -> list[Telemetry]:
        batches = []
        while self.link is not None and not self.link.telemetry.empty():
            batches.append(self.link.telemetry.get_nowait())
        if batches and batches[-1].count:
            self.position = float(batches[-1].samples["obsv_position"][-1])
        return batches

    # ---- streaming -----------------------------------------------------------------------

    def stream_chunk(self, chunk: Chunk, clock_offset_s: float = 0.0) -> None:
        """Send one chunk of this motor's setpoints; a chunk that cannot be streamed is a fault.
        clock_offset_s: schedule clock minus host clock. Chunks of a stopped job are refused."""
        if chunk.job_id in self._aborted:
            self.refused_chunks += 1
            return
        now = self.clock()
        if self.link is not None:
            self._handle_events(now)       # a fault the link found already aborts this job
            if chunk.job_id in self._aborted:
                return
        chunk = self._on_time_part(chunk, now, clock_offset_s)
        problem = self._chunk_problem(chunk, now, clock_offset_s)
        if problem:
            self._fault(problem, now, job=chunk.job_id)
            return
        stream = self.stream
        index = self._replacement_index(chunk) if chunk.replace else stream.next_index
        try:
            self.link.send_setpoints(index, stream.epoch_us + index * stream.interval_us, stream.interval_us,
                                     chunk.positions, chunk.velocities, chunk.accelerations,
                                     end_of_stream=chunk.end_of_job, replace=chunk.replace)
        except (LinkError, ValueError) as error:
            self._handle_events(now)       # the link may have dropped the stream a moment ago
            if chunk.job_id not in self._aborted:
                self._fault(f"chunk {chunk.sequence} not sent: {error}", now, job=chunk.job_id)
            return
        stream.keep_sent(index, chunk.positions)
        stream.next_index = index + len(chunk.positions)
        stream.next_sequence = chunk.sequence + 1
        stream.ended = chunk.end_of_job

    def _on_time_part(self, chunk: Chunk, now: float, clock_offset_s: float) -> Chunk:
        """A replacement (a stop on the path, re-timed by the planner) that arrives later than
        min_lead_s before it is due loses its first samples, those the driver may already be
        executing, instead of the whole job faulting into an uncoordinated driver halt: the stop
        starts that much later on the same profile, shifted to continue from the position sent for
        its new first sample. Unshifted, the seam would step by the profile's deceleration over the
        dropped time (0.9 mm after 30 ms of a 0.15 s stop from 0.3 m/s); shifted, only the speed
        steps (0.06 m/s there) and the stop ends that much farther along its tangent. A plain chunk
        that is late stays a fault: the planner is behind."""
        if not chunk.replace or self.stream is None or self.stream.job_id != chunk.job_id:
            return chunk
        short_s = self.settings.min_lead_s - (chunk.start_time_s - clock_offset_s - now)
        if short_s <= 0.0:
            return chunk
        drop = math.ceil(short_s / chunk.interval_s - 1e-9)
        if drop >= len(chunk.positions):
            return chunk                   # all of it too late: the lead check faults it
        self.late_replacements += 1
        LOG.warning("%s: replacing chunk %d of job %s arrived %.1f ms late: its first %d samples dropped",
                    self.settings.motor, chunk.sequence, chunk.job_id, short_s * 1e3, drop)
        start_time_s = chunk.start_time_s + drop * chunk.interval_s
        sent = self.stream.sent_at(round((start_time_s - self.stream.start_time_s) / chunk.interval_s))
        shift = 0.0 if sent is None else sent - float(chunk.positions[drop])
        return dataclasses.replace(chunk, start_time_s=start_time_s, positions=chunk.positions[drop:] + shift,
                                   velocities=chunk.velocities[drop:], accelerations=chunk.accelerations[drop:])

    def _chunk_problem(self, chunk: Chunk, now: float, clock_offset_s: float) -> str | None:
        """Why this chunk cannot continue the stream, None when it can (a new job's first
        chunk starts a stream)."""
        if self.state != READY:
            return f"chunk {chunk.sequence} arrived while the driver is {self.state}"
        lead = chunk.start_time_s - clock_offset_s - now
        self.min_lead_s = min(self.min_lead_s, lead)
        if lead < self.settings.min_lead_s:
            return (f"chunk {chunk.sequence} arrived {lead * 1e3:.1f} ms before it is due "
                    f"(less than the {self.settings.min_lead_s * 1e3:.0f} ms needed to repair a loss)")
        interval_us = round(chunk.interval_s * 1e6)
        if interval_us != self.configure.setpoint_interval_us:
            return (f"chunk {chunk.sequence}: sample interval {chunk.interval_s:g} s, the driver is "
                    f"configured for {self.configure.setpoint_interval_us} us")
        if self.stream is None or self.stream.job_id != chunk.job_id:
            return self._start_stream(chunk, clock_offset_s, interval_us)
        stream = self.stream
        if chunk.sequence != stream.next_sequence:
            return f"chunk {stream.next_sequence} of job {chunk.job_id} is missing (got {chunk.sequence})"
        if chunk.replace:
            return self._replacement_problem(chunk)
        offset = (chunk.start_time_s - stream.start_time_s) / chunk.interval_s - stream.next_index
        if abs(offset) > 0.25:
            return f"chunk {chunk.sequence} starts {offset:+.2f} samples off the stream's grid"
        return None

    def _replacement_index(self, chunk: Chunk) -> int:
        """The stream index of a replacing chunk's first sample."""
        return round((chunk.start_time_s - self.stream.start_time_s) / chunk.interval_s)

    def _replacement_problem(self, chunk: Chunk) -> str | None:
        """A replacement must start on the stream's grid, within what was sent (the lead check
        before it keeps it after the sample executing now)."""
        exact = (chunk.start_time_s - self.stream.start_time_s) / chunk.interval_s
        index = self._replacement_index(chunk)
        if abs(exact - index) > 0.25:
            return f"replacing chunk {chunk.sequence} starts {exact - index:+.2f} samples off the stream's grid"
        if not 0 <= index <= self.stream.next_index:
            return (f"replacing chunk {chunk.sequence} starts at sample {index}, outside the "
                    f"{self.stream.next_index} samples sent")
        return None

    def _start_stream(self, chunk: Chunk, clock_offset_s: float, interval_us: int) -> str | None:
        if chunk.replace:
            return f"chunk {chunk.sequence} of job {chunk.job_id} replaces samples of a stream that is not running"
        if chunk.sequence != 0:
            return f"job {chunk.job_id} starts at chunk {chunk.sequence}: its first chunks are missing"
        first = float(chunk.positions[0])
        if self.position is not None and abs(first - self.position) > self.settings.start_tolerance_rad:
            return (f"job {chunk.job_id} starts at {first:.3f} rad, the motor is at {self.position:.3f} rad: "
                    f"that step is more than {self.settings.start_tolerance_rad:g} rad")
        epoch_us = self.link.driver_time_us(chunk.start_time_s - clock_offset_s)
        self.stream = _Stream(chunk.job_id, epoch_us, chunk.start_time_s, interval_us)
        self._mapping = (epoch_us, chunk.start_time_s)
        return None

    # ---- characterisation ----------------------------------------------------------------

    def command_current(self, iq_a: float, duration_s: float) -> Future:
        """Direct current iq_a for duration_s (a further command replaces it), then 0 A (the
        motor coasts); reconnect_period_s later the driver is disabled and set up again. Only
        while no job streams. The Future gives the driver's ACK."""
        if self.state != CHARACTERISING or self._measurement is not None:
            self._require_idle("direct current")
        future = self.link.command_current(iq_a, duration_s)
        self.state, self._retry_at = CHARACTERISING, math.inf
        self._current_until = self.clock() + duration_s
        return future

    def measure_rl(self, target_current_a: float, max_voltage_v: float) -> Future:
        """The driver's R/L self-measurement of both phases (it disables the driver first); the
        Future gives the MeasureResult. Afterwards the driver is set up again."""
        self._require_idle("a measurement")
        step_v = min(max_voltage_v, float(self.configure.resistance_ohm) * target_current_a)
        request = MeasureRL(target_current_a, max_voltage_v, step_v, MEASURE_STEP_CYCLES, int(Phase.A | Phase.B))
        result: Future = Future()

        def start(disabled: Future) -> None:
            if disabled.exception() is not None:
                fail(result, disabled.exception())
                return
            try:
                measuring = self.link.measure_rl(request)
            except LinkError as error:
                fail(result, error)
                return
            measuring.add_done_callback(lambda done: fail(result, done.exception()) if done.exception()
                                        else settle(result, done.result()))

        self.link.disable().add_done_callback(start)
        self.state, self._retry_at = CHARACTERISING, math.inf
        self._measurement = result
        return result

    def _require_idle(self, what: str) -> None:
        streaming = self.stream is not None or self.link_stats().driver_state == State.STREAMING
        if self.state != READY or streaming:
            raise LinkError(f"{what} needs the driver ready and no job streaming (it is {self.state}"
                            f"{', streaming' if streaming else ''})")

    def _follow_characterisation(self, now: float) -> None:
        """Once a measurement has its result, or a current command has run its time (then
        disable: the motor coasts), the set-up runs again reconnect_period_s later."""
        if self._measurement is not None and self._measurement.done():
            self._measurement = None
            self._retry_at = now + self.settings.reconnect_period_s
        elif self._current_until is not None and now >= self._current_until:
            # the driver ends the command by itself (0 A); the set-up's DISABLE comes a while
            # later, so that no late start of the command on the driver's side is cut short
            self._current_until = None
            self._retry_at = now + self.settings.reconnect_period_s

    def fail_job(self, job_id: str, reason: str) -> None:
        """A chunk this bridge cannot use at all (no column for its motor): a fault for its job."""
        if job_id not in self._aborted:
            self._fault(reason, self.clock(), job=job_id)

    # ---- operator commands ---------------------------------------------------------------

    def reset(self) -> tuple[bool, str]:
        """Acknowledge a fault: set the driver up again (clearing its latched faults; a
        gravity-loaded driver that holds keeps its position). (accepted, what happens)."""
        if self.state == READY:
            return True, "ready: nothing to reset"
        if self.state != FAULTED:
            return False, f"the driver is {self.state}: nothing to acknowledge"
        self.acknowledged, self.estopped = True, False
        if self.link is None:
            self.state, self._retry_at = DISCONNECTED, -math.inf    # reopen the port at the next poll
            return True, "reconnecting to set the driver up again"
        self._restart_setup()
        return True, "setting the driver up again"

    def release_hold(self) -> tuple[bool, str]:
        """Let a driver that holds after a fault go (DISABLE: a gravity-loaded axis falls or
        rests on its brake). Only out of service: a ready driver is not released."""
        if self.state != FAULTED:
            return False, f"the driver is {self.state}, not faulted: nothing to release"
        if self.link is None or self.link.version is None:
            return False, "no link to the driver: it keeps holding"
        try:
            self.link.disable()
        except LinkError as error:
            return False, f"release not sent: {error}"
        return True, "DISABLE sent: the driver lets go"

    def estop(self, reason: str = "emergency stop") -> None:
        """Stop at once: ESTOP (hold where the rotor is with full current, no ramp), the stream
        dropped; the driver stays out of service until reset()."""
        now = self.clock()
        sent = False
        if self.link is not None and self.link.version is not None:
            try:
                self.link.emergency_stop()
                sent = True
            except LinkError:
                pass
        already = self.estopped
        self.estopped = True
        self._known_faults |= Fault.EMERGENCY_STOP
        if not already:
            self._fault(reason if sent else f"{reason} (not sent: no link to the driver)", now, halted=True)

    def service_state(self) -> str:
        """What the run layer shows: ready, faulted or holding (both waiting), or on the way."""
        if self.state != FAULTED:
            return self.state
        holding = self.link is not None and self.link_stats().driver_state == State.HOLDING
        stop = "emergency stop, " if self.estopped else ""
        return f"holding: {stop}waiting for reset or release" if holding else f"faulted: {stop}waiting for reset"

    def halt_with_peer(self, report_motor: str, values: dict[str, str], reason: str) -> bool:
        """A peer's fault report (/motors/faults): when another motor's driver halted by itself
        for the job this one streams (its bridge reports kind 'fault'), halt here too, at once.
        Uncoordinated halts leave the path: on CoreXY, a stopped a with b still moving for the
        20-30 ms until the job's FAILED arrives is a millimetre off it. The planner's liveness
        faults (kind 'liveness') and the run layer's (no kind) come with a halt on the path and
        are left to it. Whether it halted."""
        job_id = values.get("job_id", "")
        if (report_motor == self.settings.motor or values.get("kind") != "fault" or not job_id
                or self.stream is None or self.stream.job_id != job_id):
            return False
        self.abort(job_id, reason)
        return True

    def abort(self, job_id: str, reason: str) -> None:
        """The job failed elsewhere: stop this driver's part of it (HALT: ramp to rest)."""
        self._aborted.add(job_id)
        if self.stream is None or self.stream.job_id != job_id:
            return
        self.stream = None
        LOG.warning("%s: job %s aborted (%s): halting", self.settings.motor, job_id, reason)
        if self.link is not None and self.link.version is not None:
            self._send_quietly(self.link.halt)

    # ---- clocks and figures --------------------------------------------------------------

    def schedule_time(self, driver_time_us: int, clock_offset_s: float = 0.0) -> float:
        """Schedule-clock time of a driver timestamp: through the mapping the last stream was
        scheduled with (exact for its samples), else through the link's clock estimate."""
        if self._mapping is not None:
            epoch_us, start = self._mapping
            return start + (int(driver_time_us) - epoch_us) * 1e-6
        if self.link is not None and self._clock_known():
            return self.link.host_time(int(driver_time_us)) + clock_offset_s
        return math.nan

    def clock_offset_ns(self) -> int | None:
        """Schedule time minus driver time (ns) as the last stream was scheduled."""
        if self._mapping is None:
            return None
        epoch_us, start = self._mapping
        return int(round(start * 1e9)) - epoch_us * 1000

    def link_stats(self) -> LinkStats:
        return self.link.stats() if self.link is not None else LinkStats()

    def figures(self) -> dict:
        """Link quality over every connection so far (counters add up), plus the present link."""
        stats = self.link_stats()
        figures = {name: self._totals[name] + getattr(stats, name) for name in COUNTERS}
        figures.update(
            state=self.state, port=self.port_name, connections=self.connections, faults=self.faults_reported,
            crc_errors=self._crc_total + stats.crc_errors, rejected_frames=self._rejected_total + sum(stats.rejected.values()),
            nacks=sum(stats.nacks.values()), latency_last_ms=stats.latency_last_s * 1e3,
            latency_mean_ms=stats.latency_mean_s * 1e3, latency_max_ms=stats.latency_max_s * 1e3,
            buffer_fill=stats.buffer_fill, buffer_capacity=stats.buffer_capacity,
            driver_state=State(stats.driver_state).name, driver_faults=fault_names(stats.driver_faults),
            stream_job=self.stream.job_id if self.stream else "", min_lead_ms=self.min_lead_s * 1e3,
            service=self.service_state(), estopped=self.estopped, refused_chunks=self.refused_chunks,
            late_replacements=self.late_replacements)
        offset = self.clock_offset_ns()
        if offset is not None:
            figures["clock_offset_ns"] = offset
        return figures

    def close(self) -> None:
        """Leave the motor safe: halt and disable (each waited for briefly), then close. A
        gravity-loaded driver is halted only: it holds, and its watchdog then makes it hold
        for good (HOLD_ON_FAULT) until an operator releases it."""
        link = self.link
        if link is not None and link.version is not None and link.alive:
            commands = (link.halt,) if self.settings.holds_on_fault else (link.halt, link.disable)
            for command in commands:
                try:
                    command().result(timeout=0.5)
                except (LinkError, TimeoutError):   # a driver that does not answer disables itself
                    break
        self._close_link()
