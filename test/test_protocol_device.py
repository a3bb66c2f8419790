"""The driver's end of the protocol: duplicate window, setpoint stream, admission, bursts."""
import os

import numpy as np
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from motor_driver_bridge import device_side, protocol
from motor_driver_bridge.device_side import (
    BurstDetector, DeviceEndpoint, SequenceWindow, SetpointStream, admit)
from motor_driver_bridge.protocol import (
    Ack, CurrentCommand, Enable, Fault, GetVersion, Halt, Heartbeat, MeasureRL, MessageDecoder,
    Result, SetpointBlock, State, to_wire)

from test_protocol_messages import valid_configure

INTERVAL = 1000


def block(start, count, time0=1_000_000, end=False):
    """Samples start..start+count-1 of a stream whose sample 0 is due at time0."""
    index = np.arange(start, start + count)
    return SetpointBlock(start, time0 + start * INTERVAL, INTERVAL, index * 0.5, index * 1.0,
                         index * 0.0, end)


def test_window_marks_and_recognises_recent_sequence_numbers():
    window = SequenceWindow()
    assert not window.seen(5)
    for seq in (5, 6, 8):
        window.mark(seq)
    assert window.seen(5) and window.seen(6) and window.seen(8)
    assert not window.seen(7) and not window.seen(9)
    window.mark(7)
    assert window.seen(7)


def test_window_wraps_and_treats_very_old_numbers_as_seen():
    window = SequenceWindow()
    window.reset(0xFFFE)
    window.mark(0x0001)
    assert window.seen(0xFFFE) and window.seen(0x0001)
    assert not window.seen(0xFFFF) and not window.seen(0x0000)
    window.mark(0x0001 + protocol.SEQ_WINDOW)
    assert window.seen(0xFFFF)           # fell out of the window: not a fresh command
    assert not window.seen(0x0002 + protocol.SEQ_WINDOW)


@settings(max_examples=60, derandomize=True, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=60))
def test_window_agrees_with_a_set_of_recent_numbers(steps):
    window = SequenceWindow()
    executed, seq = set(), 0x10000 - 20    # starts near the wrap
    for step in steps:
        seq = (seq + step % 3) & 0xFFFF if step % 2 else (seq - step % 5) & 0xFFFF
        window.mark(seq)
        executed.add(seq)
    newest = window.last
    for behind in range(protocol.SEQ_WINDOW):
        candidate = (newest - behind) & 0xFFFF
        assert window.seen(candidate) == (candidate in executed)


def test_endpoint_flags_duplicates_only_after_a_success():
    endpoint = DeviceEndpoint()
    [hello] = endpoint.feed(to_wire(GetVersion(), 40))
    endpoint.ack(hello, Result.OK, state=0, faults=0, driver_time_us=0)
    [enable] = endpoint.feed(to_wire(Enable(), 41))
    assert not enable.duplicate
    endpoint.ack(enable, Result.NOT_CONFIGURED, state=0, faults=Fault.NOT_CONFIGURED,
                 driver_time_us=0)
    [again] = endpoint.feed(to_wire(Enable(), 41))
    assert not again.duplicate                  # a nacked command is judged afresh
    endpoint.ack(again, Result.OK, state=1, faults=0, driver_time_us=0)
    [third] = endpoint.feed(to_wire(Enable(), 41, flags=protocol.HeaderFlag.RETRANSMIT))
    assert third.duplicate


def test_two_copies_in_one_read_run_once():
    endpoint = DeviceEndpoint()
    wire = to_wire(Enable(), 5) + to_wire(Enable(), 5, flags=protocol.HeaderFlag.RETRANSMIT)
    flags = []
    for command in endpoint.feed(wire):
        flags.append(command.duplicate)
        result = Result.DUPLICATE if command.duplicate else Result.OK
        endpoint.ack(command, result, state=1, faults=0, driver_time_us=0)
    assert flags == [False, True]


def test_get_version_starts_a_new_session():
    endpoint = DeviceEndpoint()
    for seq in (100, 101):
        [command] = endpoint.feed(to_wire(Heartbeat(), seq))
        endpoint.ack(command, Result.OK, state=0, faults=0, driver_time_us=0)
    [hello] = endpoint.feed(to_wire(GetVersion(), 1))
    assert not hello.duplicate
    [first] = endpoint.feed(to_wire(Heartbeat(), 2))
    assert not first.duplicate


def test_endpoint_acks_answer_the_command_with_its_own_sequence():
    endpoint = DeviceEndpoint()
    host = MessageDecoder()
    [command] = endpoint.feed(to_wire(Heartbeat(), 9))
    wires = [endpoint.ack(command, Result.OK, state=1, faults=0, driver_time_us=77,
                          next_sample=5, buffer_fill=3) for _ in range(2)]
    frames = host.feed(b"".join(wires))
    assert [(f.seq, f.ack) for f in frames] == [(0, 9), (1, 9)]
    assert frames[0].message == Ack(Result.OK, 1, 0, 5, 3, 0, 77)


def test_endpoint_returns_bad_frames_with_their_nack():
    endpoint = DeviceEndpoint()
    bad = protocol.framing.encode_frame(bytes([protocol.MsgType.CURRENT, 0, 4, 0, 0, 0, 1]))
    [command] = endpoint.feed(b"\x13\x37\x00" + bad)
    assert command.message is None and command.nack == Result.BAD_LENGTH and command.seq == 4
    assert endpoint.rejected == 2


def test_stream_stores_contiguously_and_hands_out_in_order():
    stream = SetpointStream(capacity=100, interval_us=INTERVAL)
    assert stream.offer(block(0, 10), now_us=0) == Result.OK
    assert stream.offer(block(20, 10), now_us=0) == Result.SETPOINT_GAP
    assert stream.offer(block(5, 10), now_us=0) == Result.OK        # overlap: 10..14 are new
    assert stream.offer(block(0, 10), now_us=0) == Result.DUPLICATE
    assert (stream.next_sample, stream.fill) == (15, 15)
    due = stream.pop_due(1_000_000 + 4 * INTERVAL)
    assert [s.index for s in due] == [0, 1, 2, 3, 4]
    assert [s.position for s in due] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert stream.fill == 10 and stream.last.index == 4


def test_stream_refuses_late_mistimed_and_overflowing_blocks():
    stream = SetpointStream(capacity=12, interval_us=INTERVAL)
    assert stream.offer(block(0, 5), now_us=1_000_000) == Result.LATE
    assert stream.offer(block(3, 5), now_us=0) == Result.SETPOINT_GAP   # no stream: starts at 0
    assert stream.offer(block(0, 10), now_us=0) == Result.OK
    assert stream.offer(block(10, 5), now_us=0) == Result.BUFFER_FULL
    assert stream.offer(block(10, 2, time0=1_000_001), now_us=0) == Result.BAD_TIMING
    odd = SetpointBlock(10, 1_010_000, 500, [0.0], [0.0], [0.0])
    assert stream.offer(odd, now_us=0) == Result.BAD_TIMING
    stream.pop_due(1_000_000 + 9 * INTERVAL)
    assert stream.offer(block(10, 2), now_us=1_000_000 + 10 * INTERVAL) == Result.LATE
    assert stream.offer(SetpointBlock(10, 1_010_000, INTERVAL, [], [], []), 0) == Result.BAD_VALUE


def test_stream_gap_is_a_due_sample_not_held():
    stream = SetpointStream(capacity=100, interval_us=INTERVAL)
    assert not stream.gap(5_000_000)
    stream.offer(block(0, 3), now_us=0)
    stream.pop_due(1_000_000 + 2 * INTERVAL)
    assert not stream.gap(1_000_000 + 3 * INTERVAL - 1)
    assert stream.gap(1_000_000 + 3 * INTERVAL)
    assert stream.offer(block(3, 3), now_us=1_000_000 + 3 * INTERVAL) == Result.LATE


def test_stream_ends_after_its_final_sample_and_reports_index_zero():
    stream = SetpointStream(capacity=100, interval_us=INTERVAL)
    stream.offer(block(0, 4, end=True), now_us=0)
    assert stream.offer(block(4, 2), now_us=0) == Result.BAD_VALUE     # after the end
    due = stream.pop_due(2_000_000)
    assert [s.final for s in due] == [False, False, False, True]
    assert not stream.active and stream.next_sample == 0 and stream.last.index == 3
    assert not stream.gap(3_000_000)
    assert stream.offer(block(0, 2, time0=4_000_000), now_us=3_000_000) == Result.OK


def test_admit_follows_the_state_table():
    setpoints = block(0, 1)
    assert admit(valid_configure(), State.DISABLED, Fault.NOT_CONFIGURED) == (Result.OK, 0)
    assert admit(valid_configure(), State.IDLE, 0) == (Result.WRONG_STATE, 0)
    assert admit(Enable(), State.DISABLED, Fault.NOT_CONFIGURED) == (Result.NOT_CONFIGURED, 0)
    assert admit(Enable(), State.DISABLED, Fault.WATCHDOG_TIMEOUT) == (Result.FAULT_ACTIVE, 0)
    assert admit(Enable(), State.DISABLED, 0) == (Result.OK, 0)
    assert admit(setpoints, State.DISABLED, 0) == (Result.WRONG_STATE, 0)
    assert admit(setpoints, State.STREAMING, 0) == (Result.OK, 0)
    assert admit(CurrentCommand(0.5, 0.0, 1000), State.STREAMING, 0) == (Result.WRONG_STATE, 0)
    assert admit(Halt(), State.MEASURING, Fault.OVER_CURRENT) == (Result.OK, 0)
    assert admit(Enable(), State.MEASURING, 0) == (Result.BUSY, 0)
    measure = MeasureRL(1.0, 5.0, 2.0, 10, 3)
    assert admit(measure, State.DISABLED, 0) == (Result.OK, 0)
    assert admit(measure, State.IDLE, 0) == (Result.WRONG_STATE, 0)


def test_admit_names_the_bad_field_by_offset():
    assert admit(valid_configure(inductance_h=-1.0), State.DISABLED, 0) == (Result.BAD_VALUE, 4)
    assert admit(valid_configure(resistance_ohm=0.0), State.IDLE, 0) == (Result.BAD_VALUE, 0)
    assert admit(CurrentCommand(1.0, 0.0, 0), State.IDLE, 0) == (Result.BAD_VALUE, 8)
    assert admit(MeasureRL(1.0, 5.0, 2.0, 10, 0), State.IDLE, 0) == (Result.BAD_VALUE, 14)


def test_burst_detector_counts_within_fixed_windows():
    detector = BurstDetector(limit=3, window_us=1000)
    assert not detector.update(0, 0)
    assert not detector.update(2, 500)
    assert detector.update(3, 900)
    assert not detector.update(4, 1100)    # a new window counts from here
    assert not detector.update(6, 1500)
    assert detector.update(7, 1999)


def test_pty_pair_is_raw_in_both_directions():
    pair = device_side.open_pty()
    try:
        port = serial.Serial(pair.path, timeout=1)
        every_byte = bytes(range(256))
        device_side.write_all(pair.master_fd, every_byte)
        assert port.read(256) == every_byte
        port.write(every_byte)
        received = b""
        while len(received) < 256:
            received += os.read(pair.master_fd, 256)
        assert received == every_byte
        port.close()
    finally:
        pair.close()
