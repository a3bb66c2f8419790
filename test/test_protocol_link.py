"""The host link over a real pseudo-terminal, against a minimal in-test driver that acks.

The responder is the smallest driver that follows the specification (built on device_side);
each test makes it lose particular frames or acks, or fall silent, and checks what the link
does about it. Waits are bounded only to turn a hang into a failure.
"""
import os
import queue
import select
import threading
import time
from collections import Counter

import numpy as np
import pytest
from cobs import cobs

from motor_driver_bridge.framing import crc16
from motor_driver_bridge.device_side import (
    DeviceEndpoint, SetpointStream, admit_command, open_pty, write_all)
from motor_driver_bridge.link import (
    DRIVER_FAULT, LINK_LOST, LINK_UP, SETPOINT_FAULT, STATUS, CommandFailed, Link, LinkError,
    LinkSettings, RetransmitTimer)
from motor_driver_bridge.protocol import (
    PROTOCOL_MAJOR, PROTOCOL_MINOR, SEQ_WINDOW, TELEMETRY_DTYPE, ClearFaults, Configure, Disable,
    EmergencyStop, Enable, Fault,
    GetVersion, Halt, HeaderFlag, MeasureResult, MeasureRL, MeasureStatus, Result,
    SetpointBlock, State, Status, StatusReason, Telemetry, Version, pack)

from test_protocol_messages import valid_configure

INTERVAL = 1000
FAST = LinkSettings(retransmit_timeout_s=0.03, heartbeat_interval_s=0.02, link_timeout_s=0.5,
                    command_timeout_s=2.0)
QUIET = LinkSettings(retransmit_timeout_s=0.03, heartbeat_interval_s=10.0, link_timeout_s=20.0,
                     command_timeout_s=2.0)
WAIT = 10.0


def now_us() -> int:
    return int(time.monotonic() * 1e6)


def once(predicate):
    """A predicate that holds for the first command it matches, then never again."""
    fired = []

    def check(command):
        if not fired and predicate(command):
            fired.append(command)
            return True
        return False
    return check


def never(command):
    return False


class Responder:
    """A driver on the pty's master end: acks every command, keeps the setpoint stream."""

    def __init__(self, master_fd: int, capacity: int = 1000):
        self.fd = master_fd
        self.capacity = capacity
        self.endpoint = DeviceEndpoint()
        self.stream = SetpointStream(capacity, INTERVAL)
        self.state, self.faults = State.DISABLED, int(Fault.NOT_CONFIGURED)
        self.executed = Counter()      # message class name -> times it ran
        self.seen = []                 # (seq, flags, class name) of every command received
        self.lose_incoming = never     # command -> True: it never arrived
        self.lose_ack = never          # command -> True: it ran, its ACK got lost
        self.silent = threading.Event()
        self.lock = threading.RLock()    # the test thread sends too
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def write(self, wire: bytes) -> None:
        with self.lock:
            write_all(self.fd, wire)

    def emit(self, message, ack: int = 0, skip: int = 0) -> None:
        """Send a driver frame; skip: how many driver frames were lost just before it."""
        with self.lock:
            self.endpoint.seq = (self.endpoint.seq + skip) & 0xFFFF
            write_all(self.fd, self.endpoint.send(message, ack))

    def _run(self) -> None:
        while not self._stop.is_set():
            if select.select([self.fd], [], [], 0.02)[0]:
                data = os.read(self.fd, 4096)
                with self.lock:
                    self._handle(data)

    def _handle(self, data: bytes) -> None:
        for command in self.endpoint.feed(data):
            name = type(command.message).__name__
            self.seen.append((command.seq, command.flags, name))
            if self.silent.is_set() or self.lose_incoming(command):
                continue
            result, detail = self._execute(command)
            ack = self.endpoint.ack(command, result, state=self.state, faults=self.faults,
                                    driver_time_us=now_us(), next_sample=self.stream.next_sample,
                                    buffer_fill=self.stream.fill, detail=detail)
            if not self.lose_ack(command):
                self.write(ack)
            self._reply(command, result)

    def _execute(self, command) -> tuple[Result, int]:
        message = command.message
        result, detail = admit_command(command, self.state, self.faults)
        if result == Result.OK and isinstance(message, SetpointBlock):
            result = self.stream.offer(message, now_us())
        if result == Result.OK:
            self.executed[type(message).__name__] += 1
            self._apply(message)
        return result, detail

    def _apply(self, message) -> None:
        if isinstance(message, Configure):
            self.faults &= ~Fault.NOT_CONFIGURED
        elif isinstance(message, Enable):
            self.state = State.IDLE
        elif isinstance(message, SetpointBlock):
            self.state = State.STREAMING
        elif isinstance(message, (Halt, Disable)):
            self.stream.reset()
            self.state = State.DISABLED if isinstance(message, Disable) else State.IDLE
        elif isinstance(message, EmergencyStop):
            self.stream.reset()
            self.faults |= Fault.EMERGENCY_STOP
            self.state = State.HOLDING if self.state != State.DISABLED else State.DISABLED
        elif isinstance(message, ClearFaults):
            self.faults &= Fault.NOT_CONFIGURED
            self.state = State.IDLE if self.state == State.HOLDING else self.state

    def _reply(self, command, result: Result) -> None:
        if isinstance(command.message, GetVersion):
            self.emit(Version(PROTOCOL_MAJOR, PROTOCOL_MINOR, 0, 3, 1, self.capacity, 1024,
                              16384, 40000, 1234, "test-rig"), ack=command.seq)
        if isinstance(command.message, MeasureRL) and result == Result.OK:
            self.emit(MEASURED, ack=command.seq)

    def held(self) -> list:
        """Every sample the stream holds, in order (empties it)."""
        with self.lock:
            return self.stream.pop_due(2**63)


MEASURED = MeasureResult(MeasureStatus.OK, 3, 1.19, 1.21, 2.4e-3, 2.6e-3)


@pytest.fixture
def rig():
    """rig(settings) -> (link, responder): a handshaken link to a fresh responder."""
    made = []

    def make(settings=FAST, capacity=1000, first_seq=None):
        pair = open_pty()
        responder = Responder(pair.master_fd, capacity)
        link = Link.open(pair.path, settings=settings)
        if first_seq is not None:
            link._seq = first_seq       # nothing is sent before the handshake
        made.append((link, responder, pair))
        link.handshake(WAIT)
        return link, responder

    yield make
    for link, responder, pair in made:
        errors = link.stats().internal_errors
        link.close()
        responder.stop()
        pair.close()
        assert errors == 0, "the reader thread raised (see the log)"


def wait_for(condition, timeout=WAIT) -> bool:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(0.005)
    return True


def events_until(link, kind, timeout=WAIT) -> list:
    """The link's events up to and including the first of this kind."""
    events = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            events.append(link.events.get(timeout=0.05))
        except queue.Empty:
            continue
        if events[-1].kind == kind:
            return events
    raise AssertionError(f"no {kind} event in {[e.kind for e in events]}")


def next_event(link, kind, timeout=WAIT):
    return events_until(link, kind, timeout)[-1]


def start_streaming(link):
    link.configure(valid_configure(setpoint_interval_us=INTERVAL)).result(WAIT)
    link.enable().result(WAIT)


def send_ramp(link, samples, lead_s=1.0, end=True):
    """Send positions 0.001 * k for k < samples, sample 0 due lead_s from now."""
    k = np.arange(samples)
    start = link.driver_time_us() + int(lead_s * 1e6)
    return link.send_setpoints(0, start, INTERVAL, k * 1e-3, np.ones(samples), np.zeros(samples),
                               end_of_stream=end)


def test_handshake_reports_the_version_and_commands_are_acked(rig):
    link, responder = rig()
    assert link.version.board == "test-rig" and link.version.setpoint_capacity == 1000
    assert next_event(link, LINK_UP)
    ack = link.configure(valid_configure()).result(WAIT)
    assert ack.result == Result.OK and ack.state == State.DISABLED
    assert link.enable().result(WAIT).state == State.IDLE
    stats = link.stats()
    assert stats.latency_samples >= 2 and stats.latency_min_s <= stats.latency_max_s
    assert stats.nacks == {} and stats.rejected == {}
    assert abs(link.driver_time_us() - now_us()) < 1_000_000   # same machine clock


def test_a_nack_fails_the_future_with_its_reason(rig):
    link, responder = rig()
    with pytest.raises(CommandFailed) as error:
        link.enable().result(WAIT)
    assert error.value.result == Result.NOT_CONFIGURED
    assert link.stats().nacks == {"NOT_CONFIGURED": 1}
    assert link.stats().driver_faults == Fault.NOT_CONFIGURED


def test_commands_wait_for_the_handshake():
    pair = open_pty()
    link = Link.open(pair.path, settings=FAST)
    try:
        with pytest.raises(LinkError):
            link.enable()
    finally:
        link.close()
        pair.close()


def test_a_lost_ack_is_retransmitted_and_the_command_runs_once(rig):
    link, responder = rig(QUIET)
    responder.lose_ack = once(lambda c: isinstance(c.message, Configure))
    assert link.configure(valid_configure()).result(WAIT).result == Result.DUPLICATE
    assert responder.executed["Configure"] == 1
    configures = [(seq, flags) for seq, flags, name in responder.seen if name == "Configure"]
    assert len(configures) >= 2 and len({seq for seq, _ in configures}) == 1
    assert configures[1][1] & HeaderFlag.RETRANSMIT
    stats = link.stats()
    assert stats.retransmissions >= 1 and stats.duplicates >= 1


def test_a_lost_block_ack_does_not_store_samples_twice(rig):
    link, responder = rig(QUIET)
    start_streaming(link)
    responder.lose_ack = once(lambda c: isinstance(c.message, SetpointBlock))
    [future] = send_ramp(link, 40)
    assert future.result(WAIT) == 40
    assert responder.executed["SetpointBlock"] == 1
    assert [name for _, _, name in responder.seen].count("SetpointBlock") >= 2
    assert link.stats().duplicates >= 1
    assert [s.index for s in responder.held()] == list(range(40))


def test_a_lost_block_is_resent_and_the_stream_stays_in_order(rig):
    link, responder = rig()
    start_streaming(link)
    responder.lose_incoming = once(
        lambda c: isinstance(c.message, SetpointBlock) and c.message.start_index == 62)
    futures = send_ramp(link, 5 * 62)
    confirmed = [f.result(WAIT) for f in futures]
    assert all(held >= 62 * (k + 1) for k, held in enumerate(confirmed))
    assert link.next_sample == 310
    held = responder.held()
    assert [s.index for s in held] == list(range(310))
    assert np.allclose([s.position for s in held], np.arange(310) * 1e-3)
    assert held[-1].final
    stats = link.stats()
    assert stats.retransmissions >= 1 and stats.nacks.get("SETPOINT_GAP", 0) >= 1


def test_sequence_numbers_wrap_in_the_middle_of_a_repair(rig):
    link, responder = rig(first_seq=0xFFF8)
    start_streaming(link)
    responder.lose_incoming = once(
        lambda c: isinstance(c.message, SetpointBlock) and c.message.start_index == 62)
    futures = send_ramp(link, 5 * 62)
    assert [f.result(WAIT) >= 62 * (k + 1) for k, f in enumerate(futures)] == [True] * 5
    assert [s.index for s in responder.held()] == list(range(310))
    seqs = [seq for seq, _, _ in responder.seen]
    assert max(seqs) >= 0xFFF8 and min(seqs) < 0x20


def test_a_gap_that_cannot_be_repaired_in_time_is_a_fault(rig):
    link, responder = rig()
    start_streaming(link)
    responder.lose_incoming = (
        lambda c: isinstance(c.message, SetpointBlock) and c.message.start_index == 62)
    futures = send_ramp(link, 3 * 62, lead_s=0.6)
    event = next_event(link, SETPOINT_FAULT)
    assert event.detail[1] == 62
    assert futures[0].result(WAIT) >= 62
    for future in futures[1:]:
        with pytest.raises(LinkError):
            future.result(WAIT)
    assert wait_for(lambda: responder.executed["Halt"] == 1)
    assert link.stats().deadline_misses == 1


def test_heartbeat_loss_is_detected_and_recovery_reported(rig):
    link, responder = rig()
    assert next_event(link, LINK_UP)
    responder.silent.set()
    next_event(link, LINK_LOST)
    assert not link.alive
    assert wait_for(lambda: link.stats().heartbeats_missed >= 1)
    responder.silent.clear()
    next_event(link, LINK_UP)
    assert link.alive


def test_telemetry_arrives_in_order_and_losses_are_counted(rig):
    link, responder = rig(QUIET)
    samples = np.zeros(5, TELEMETRY_DTYPE)
    samples["cur_q"] = [0.1, 0.2, 0.3, 0.4, 0.5]
    responder.emit(Telemetry(0, samples))
    responder.emit(Telemetry(5, samples))
    responder.emit(Telemetry(15, samples), skip=1)       # one driver frame lost on the way
    batches = [link.telemetry.get(timeout=WAIT) for _ in range(3)]
    assert [b.first_sample for b in batches] == [0, 5, 15]
    assert np.array_equal(batches[2].samples["cur_q"], samples["cur_q"])
    stats = link.stats()
    assert (stats.telemetry_samples, stats.telemetry_lost, stats.drops) == (15, 5, 1)


def test_garbage_on_the_line_is_counted_and_the_link_carries_on(rig):
    link, responder = rig(QUIET)
    payload = pack(Telemetry(0, np.ones(2, TELEMETRY_DTYPE)), 0)
    flipped = bytearray(payload)
    flipped[12] ^= 0x40              # one bit, after the CRC was taken: always detected
    corrupted = cobs.encode(bytes(flipped) + crc16(payload).to_bytes(2, "little")) + b"\x00"
    responder.write(b"\x07\x99\x98\x00" + corrupted + b"\xff" * 1200 + b"\x00")
    responder.emit(Halt())                               # a host-only type from the driver
    assert link.configure(valid_configure()).result(WAIT).result == Result.OK
    assert wait_for(lambda: sum(link.stats().rejected.values()) == 4)
    assert link.stats().rejected == {"cobs": 1, "crc": 1, "oversize": 1, "unknown_type": 1}


def test_measurement_result_resolves_the_request(rig):
    link, responder = rig()
    link.configure(valid_configure()).result(WAIT)
    assert link.measure_rl(MeasureRL(1.0, 6.0, 3.0, 20, 3)).result(WAIT) == MEASURED


def test_status_reports_and_new_faults_become_events(rig):
    link, responder = rig(QUIET)
    with responder.lock:
        responder.state, responder.faults = State.HOLDING, responder.faults | Fault.OVER_CURRENT
        status = Status(now_us(), responder.state, StatusReason.FAULT, responder.faults,
                        0, 0, 0, 23.9)
        responder.emit(status)
    assert next_event(link, DRIVER_FAULT).detail == Fault.NOT_CONFIGURED   # from the handshake
    assert next_event(link, STATUS).detail == status
    assert next_event(link, DRIVER_FAULT).detail == Fault.OVER_CURRENT
    assert link.stats().driver_state == State.HOLDING


def test_setpoints_the_driver_would_refuse_are_refused_before_sending(rig):
    link, responder = rig(QUIET)
    start_streaming(link)
    start = link.driver_time_us() + 2_000_000
    with pytest.raises(ValueError):
        link.send_setpoints(0, start, INTERVAL, [0.0, np.nan], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError):
        link.send_setpoints(0, start, INTERVAL, [0.0, 1.0], [0.0], [0.0, 0.0])
    with pytest.raises(LinkError):
        link.send_setpoints(5, start + 5 * INTERVAL, INTERVAL, [0.0], [0.0], [0.0])
    assert "SetpointBlock" not in {name for _, _, name in responder.seen}


def test_the_stream_must_be_contiguous(rig):
    link, responder = rig(QUIET)
    start_streaming(link)
    start = link.driver_time_us() + 2_000_000
    link.send_setpoints(0, start, INTERVAL, np.zeros(10), np.zeros(10), np.zeros(10))
    with pytest.raises(LinkError):
        link.send_setpoints(11, start + 11 * INTERVAL, INTERVAL, [0.0], [0.0], [0.0])
    with pytest.raises(LinkError):
        link.send_setpoints(10, start + 10 * INTERVAL + 1, INTERVAL, [0.0], [0.0], [0.0])
    with pytest.raises(LinkError):
        link.send_setpoints(0, start, INTERVAL, [0.0], [0.0], [0.0])
    [future] = link.send_setpoints(10, start + 10 * INTERVAL, INTERVAL, [0.0], [0.0], [0.0],
                                   end_of_stream=True)
    assert future.result(WAIT) == 11
    with pytest.raises(LinkError):
        link.send_setpoints(11, start + 11 * INTERVAL, INTERVAL, [0.0], [0.0], [0.0])
    with pytest.raises(LinkError):      # the driver is still running it
        link.send_setpoints(0, start + 50_000, INTERVAL, [0.0], [0.0], [0.0])
    link.halt().result(WAIT)
    [future] = link.send_setpoints(0, link.driver_time_us() + 2_000_000, INTERVAL,
                                   [1.0], [0.0], [0.0])
    assert future.result(WAIT) == 1


def test_unacknowledged_frames_hold_the_sequence_window(rig):
    link, responder = rig(QUIET)
    responder.lose_incoming = lambda command: True
    futures = [link.set_telemetry(1000 + k, 5) for k in range(SEQ_WINDOW + 8)]
    assert wait_for(lambda: link.stats().retransmissions >= 2 * SEQ_WINDOW)
    sent = {seq for seq, _, name in responder.seen if name == "SetTelemetry"}
    assert len(sent) == SEQ_WINDOW
    responder.lose_incoming = never
    assert all(f.result(WAIT).result in (Result.OK, Result.DUPLICATE) for f in futures)
    assert responder.executed["SetTelemetry"] == SEQ_WINDOW + 8


def test_the_retransmit_timeout_follows_the_round_trips():
    timer = RetransmitTimer(least_s=0.03, most_s=0.4)
    assert timer.timeout_s() == 0.03                       # nothing measured yet: the least
    for _ in range(50):
        timer.add(0.005)
    assert timer.timeout_s() == 0.03                       # a fast link stays at the least
    for rtt in [0.08, 0.12] * 25:
        timer.add(rtt)
    busy = timer.timeout_s()
    assert 0.1 < busy < 0.4                                # a slow, jittery one waits longer
    for _ in range(50):
        timer.add(1.0)
    assert timer.timeout_s() == 0.4                        # up to the most
