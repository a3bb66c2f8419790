"""Protocol messages: every type round-trips through the wire, layouts match the specification,
and malformed payloads are refused with the right reason."""
import math
from dataclasses import fields, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motor_driver_bridge import framing, protocol
from motor_driver_bridge.protocol import (
    DRIVER_TO_HOST, HOST_TO_DRIVER, MAX_SETPOINTS, MAX_TELEMETRY, REGISTRY, TELEMETRY_DTYPE,
    Ack, Configure, Heartbeat, MessageDecoder, MsgType, ProtocolError, SetpointBlock, Telemetry,
    pack, to_wire, unpack)

ROUND_TRIP = settings(max_examples=25, derandomize=True, deadline=None)

# Body sizes in bytes, as tabulated in docs/driver-protocol.md section 5.
BODY_SIZES = {
    MsgType.GET_VERSION: 0, MsgType.CONFIGURE: 76, MsgType.ENABLE: 0, MsgType.DISABLE: 0,
    MsgType.CURRENT: 12, MsgType.SET_TELEMETRY: 8, MsgType.HALT: 0, MsgType.HEARTBEAT: 0,
    MsgType.MEASURE_RL: 16, MsgType.CLEAR_FAULTS: 0, MsgType.ACK: 20, MsgType.VERSION: 32,
    MsgType.STATUS: 24, MsgType.MEASURE_RESULT: 18,
}

FIELD_VALUES = {
    "B": st.integers(0, 0xFF), "H": st.integers(0, 0xFFFF), "I": st.integers(0, 0xFFFFFFFF),
    "Q": st.integers(0, 2**64 - 1), "f": st.floats(width=32),
}


def field_strategy(code: str):
    if code.endswith("s"):
        return st.text(st.characters(min_codepoint=1, max_codepoint=127), max_size=int(code[:-1]))
    return FIELD_VALUES[code]


def setpoint_blocks():
    def build(start, time_us, interval, n, end, data):
        floats64 = st.floats()
        floats32 = st.floats(width=32)
        return SetpointBlock(
            start, time_us, interval,
            data.draw(st.lists(floats64, min_size=n, max_size=n)),
            data.draw(st.lists(floats32, min_size=n, max_size=n)),
            data.draw(st.lists(floats32, min_size=n, max_size=n)), end)
    return st.builds(build, st.integers(0, 2**32 - 1), st.integers(0, 2**64 - 1),
                     st.integers(0, 2**32 - 1), st.integers(0, MAX_SETPOINTS), st.booleans(),
                     st.data())


def telemetry_batches():
    # any bit pattern is a valid record, NaN payloads included: the round trip is exact
    return st.builds(
        lambda first, raw: Telemetry(first, np.frombuffer(raw, TELEMETRY_DTYPE).copy()),
        st.integers(0, 2**32 - 1),
        st.integers(0, MAX_TELEMETRY).flatmap(
            lambda n: st.binary(min_size=n * TELEMETRY_DTYPE.itemsize,
                                max_size=n * TELEMETRY_DTYPE.itemsize)))


def messages_of(cls):
    if cls is SetpointBlock:
        return setpoint_blocks()
    if cls is Telemetry:
        return telemetry_batches()
    return st.builds(cls, *(field_strategy(f.metadata["fmt"]) for f in fields(cls)))


def valid_configure(**changes) -> Configure:
    config = Configure(
        resistance_ohm=1.2, inductance_h=2.5e-3, current_bandwidth_hz=1000.0, current_kp=0.0,
        current_ki=0.0, position_kp=20.0, position_ki=0.0, position_kd=0.2, velocity_kp=0.1,
        velocity_ki=1.0, current_limit_a=2.5, supply_nominal_v=24.0, supply_min_v=18.0,
        supply_max_v=30.0, halt_decel_rad_s2=500.0, setpoint_interval_us=1000,
        telemetry_interval_us=1000, watchdog_timeout_ms=200, hold_time_ms=500,
        loop_mode=protocol.LoopMode.POSITION, telemetry_batch=10)
    return replace(config, **changes)


def test_every_type_has_a_message_class():
    assert set(REGISTRY) == set(MsgType)
    assert HOST_TO_DRIVER | DRIVER_TO_HOST == set(MsgType)
    assert not HOST_TO_DRIVER & DRIVER_TO_HOST


@pytest.mark.parametrize("msg_type", list(MsgType), ids=lambda t: t.name)
@ROUND_TRIP
@given(data=st.data(), seq=st.integers(0, 0xFFFF), ack=st.integers(0, 0xFFFF),
       flags=st.integers(0, 0xFF))
def test_round_trip_through_the_wire(msg_type, data, seq, ack, flags):
    message = data.draw(messages_of(REGISTRY[msg_type]))
    decoder = MessageDecoder(accept=MsgType)
    [frame] = decoder.feed(to_wire(message, seq, ack, flags))
    assert frame.message == message
    assert (frame.msg_type, frame.seq, frame.ack, frame.flags) == (msg_type, seq, ack, flags)
    assert decoder.rejected == 0


@pytest.mark.parametrize("msg_type", sorted(BODY_SIZES), ids=lambda t: MsgType(t).name)
def test_fixed_body_sizes_match_the_specification(msg_type):
    assert REGISTRY[msg_type].LAYOUT.size == BODY_SIZES[msg_type]


def test_variable_sizes_match_the_specification():
    assert protocol.SETPOINT_HEAD.size == 20 and protocol.SETPOINT_DTYPE.itemsize == 16
    assert protocol.TELEMETRY_HEAD.size == 8 and TELEMETRY_DTYPE.itemsize == 74
    assert protocol.TELEMETRY_1_2_DTYPE.itemsize == 70
    assert (MAX_SETPOINTS, MAX_TELEMETRY) == (62, 13)
    full = SetpointBlock(0, 0, 1000, np.zeros(MAX_SETPOINTS), np.zeros(MAX_SETPOINTS),
                         np.zeros(MAX_SETPOINTS))
    assert len(pack(full, 1)) + framing.CRC_SIZE <= framing.MAX_FRAME
    with pytest.raises(ValueError):
        SetpointBlock(0, 0, 1000, np.zeros(MAX_SETPOINTS + 1), np.zeros(MAX_SETPOINTS + 1),
                      np.zeros(MAX_SETPOINTS + 1))


def test_telemetry_fields_are_the_motor_state_bundle():
    names = ["timestamp_us", "encoder_raw", "maxl_position", "maxl_velocity", "maxl_accel",
             "maxl_jerk", "obsv_position", "obsv_velocity", "obsv_accel", "vcc_rails", "vcc_d",
             "vcc_q", "cur_cmd", "cur_d", "cur_q", "cur_q_avg"]
    assert list(TELEMETRY_DTYPE.names) == names
    offsets = [TELEMETRY_DTYPE.fields[n][1] for n in names]
    assert offsets == [0, 8, 10, 18, 22, 26, 30, 38, 42, 46, 50, 54, 58, 62, 66, 70]


def test_a_protocol_1_2_telemetry_batch_reads_with_cur_q_avg_unknown():
    """1.2 records end at cur_q; the host still reads them, cur_q_avg NaN."""
    old = np.zeros(3, dtype=protocol.TELEMETRY_1_2_DTYPE)
    old["timestamp_us"], old["cur_q"] = [1000, 2000, 3000], [0.5, 0.6, 0.7]
    body = protocol.TELEMETRY_HEAD.pack(7, 3) + old.tobytes()
    batch = protocol.Telemetry.parse(body)
    assert batch.first_sample == 7 and list(batch.samples["timestamp_us"]) == [1000, 2000, 3000]
    assert np.allclose(batch.samples["cur_q"], [0.5, 0.6, 0.7]) and np.all(np.isnan(batch.samples["cur_q_avg"]))
    new = protocol.Telemetry(7, np.zeros(3, dtype=TELEMETRY_DTYPE))
    assert protocol.Telemetry.parse(new.body()).samples.tobytes() == new.samples.tobytes()


def test_worked_examples_of_the_specification():
    assert to_wire(Heartbeat(), 0x0102).hex(" ") == "02 09 03 02 01 01 03 aa 9c 00"
    ack = Ack(protocol.Result.OK, protocol.State.STREAMING, 0, 124, 62, 0, 5_000_000)
    assert to_wire(ack, 0x0007, 0x0102).hex(" ") == (
        "02 81 02 07 03 02 01 02 02 01 02 7c 01 01 02 3e 01 01 04 40 4b 4c 01 01 01 01 03 "
        "2b 81 00")
    block = SetpointBlock(62, 5_062_000, 1000, [1000.0, 1000.001], [1.0, 1.0], [0.0, 0.0])
    assert to_wire(block, 0x0103).hex(" ") == (
        "02 05 03 03 01 01 02 3e 01 01 04 70 3d 4d 01 01 01 01 03 e8 03 01 02 02 01 01 01 01 "
        "01 01 01 04 40 8f 40 01 03 80 3f 01 01 01 09 5e ba 49 0c 02 40 8f 40 01 03 80 3f 01 "
        "01 01 03 49 72 00")
    configure = valid_configure(resistance_ohm=1.5, inductance_h=0.003, position_kd=0.25, velocity_kp=0.25,
                                supply_min_v=12.0, watchdog_timeout_ms=250,
                                control_flags=protocol.ControlFlag.NO_DECOUPLING)
    assert to_wire(configure, 0x0104).hex(" ") == (
        "02 02 03 04 01 01 01 01 07 c0 3f a6 9b 44 3b 01 03 7a 44 01 01 01 01 01 01 01 01 01 03 a0 41 01 01 "
        "01 01 01 03 80 3e 01 03 80 3e 01 03 80 3f 01 03 20 40 01 03 c0 41 01 03 40 41 01 03 f0 41 01 05 fa "
        "43 e8 03 01 03 e8 03 01 02 fa 03 f4 01 03 0a 01 03 3c 0c 00")


def test_positions_keep_sub_encoder_resolution_far_from_zero():
    step = 2 * math.pi / 16384
    block = SetpointBlock(0, 0, 1000, [5000.0, 5000.0 + step / 4], [0, 0], [0, 0])
    decoded = unpack(pack(block, 1)).message
    assert decoded.positions[1] - decoded.positions[0] == pytest.approx(step / 4, rel=1e-6)


def test_fixed_message_with_a_wrong_length_is_bad_length():
    payload = pack(valid_configure(), 1)
    for wrong in (payload[:-1], payload + b"\x00"):
        with pytest.raises(ProtocolError) as error:
            unpack(wrong)
        assert error.value.reason == framing.BAD_LENGTH


def test_setpoint_count_disagreeing_with_the_body_is_bad_length():
    payload = bytearray(pack(SetpointBlock(0, 0, 1000, [1.0, 2.0], [0, 0], [0, 0]), 1))
    payload[6 + 16] = 3   # count byte
    with pytest.raises(ProtocolError) as error:
        unpack(bytes(payload))
    assert error.value.reason == framing.BAD_LENGTH


def test_decoder_counts_unknown_types_and_returns_them_for_a_nack():
    decoder = MessageDecoder(accept=HOST_TO_DRIVER)
    odd = framing.encode_frame(bytes([0x42, 0, 9, 0, 0, 0]))
    echoed = to_wire(Ack(0, 0, 0, 0, 0, 0, 0), 3)
    short_body = framing.encode_frame(bytes([MsgType.CURRENT, 0, 10, 0, 0, 0, 1, 2]))
    frames = decoder.feed(odd + echoed + short_body)
    assert [(f.seq, f.message, f.problem) for f in frames] == [
        (9, None, framing.UNKNOWN_TYPE), (3, None, framing.UNKNOWN_TYPE),
        (10, None, framing.BAD_LENGTH)]
    assert decoder.errors == {framing.UNKNOWN_TYPE: 2, framing.BAD_LENGTH: 1}


def test_configure_problem_names_the_field():
    assert valid_configure().problem() is None
    assert valid_configure(resistance_ohm=0.0).problem() == "resistance_ohm"
    assert valid_configure(velocity_kp=math.nan).problem() == "velocity_kp"
    assert valid_configure(supply_min_v=31.0).problem() == "supply_min_v"
    assert valid_configure(supply_nominal_v=12.0).problem() == "supply_nominal_v"
    assert valid_configure(telemetry_batch=MAX_TELEMETRY + 1).problem() == "telemetry_batch"
    assert valid_configure(loop_mode=2).problem() == "loop_mode"
    assert Configure.offset_of("setpoint_interval_us") == 60
    assert Configure.offset_of("telemetry_batch") == 73
    assert Configure.offset_of("control_flags") == 74


def test_configure_control_flags_carry_the_decoupling_in_a_byte_1_0_reserved():
    default = valid_configure()
    assert default.control_flags == 0 and default.decoupling
    off = valid_configure(control_flags=protocol.ControlFlag.NO_DECOUPLING)
    assert not off.decoupling and off.problem() is None
    assert len(off.body()) == len(default.body()) == BODY_SIZES[MsgType.CONFIGURE]
    assert off.body()[74:] == b"\x01\x00" and default.body()[74:] == b"\x00\x00"
    # a 1.0 driver ignores the byte: a host must not send it flags it would not honour
    assert protocol.configure_unsupported(default, 0) is None
    assert "1.1" in protocol.configure_unsupported(off, 0)
    assert protocol.configure_unsupported(off, 1) is None


def test_the_fault_line_flag_needs_a_1_4_driver():
    """A 1.3 driver would neither pull the fault line nor stop on it: the host refuses to rely
    on it; a fault on the line holds first, like the other communication faults."""
    wired = valid_configure(control_flags=protocol.ControlFlag.FAULT_LINE)
    assert wired.on_fault_line and not valid_configure().on_fault_line
    assert "1.4" in protocol.configure_unsupported(wired, 3)
    assert protocol.configure_unsupported(wired, 4) is None
    assert protocol.Fault.FAULT_LINE & protocol.HOLD_THEN_DISABLE
    assert not protocol.Fault.FAULT_LINE & protocol.PULLS_FAULT_LINE
    assert protocol.Fault.WATCHDOG_TIMEOUT & protocol.PULLS_FAULT_LINE
    assert protocol.Fault.OVER_CURRENT & protocol.PULLS_FAULT_LINE


def test_current_gains_are_derived_when_not_given():
    kp, ki = valid_configure().current_gains()
    assert kp == pytest.approx(2 * math.pi * 1000.0 * 2.5e-3)
    assert ki == pytest.approx(2 * math.pi * 1000.0 * 1.2)
    assert valid_configure(current_kp=3.0, current_ki=40.0).current_gains() == (3.0, 40.0)


def test_encoding_out_of_range_values_raises_value_error():
    with pytest.raises(ValueError):
        valid_configure(resistance_ohm=1e40).body()
    with pytest.raises(ValueError):
        SetpointBlock(-1, 0, 1000, [0.0], [0.0], [0.0]).body()


def test_worked_examples_of_protocol_1_2():
    replacement = SetpointBlock(300, 5_300_000, 1000, [2.5, 2.5], [0.0, 0.0], [0.0, 0.0], end_of_stream=True,
                                replace=True)
    assert to_wire(replacement, 0x0105).hex(" ") == (
        "02 05 03 05 01 01 03 2c 01 01 04 20 df 50 01 01 01 01 03 e8 03 01 03 02 03 01 01 01 01 01 01 01 03 "
        "04 40 01 01 01 01 01 01 01 01 01 01 01 01 01 03 04 40 01 01 01 01 01 01 01 03 e9 91 00")
    decoded = unpack(pack(replacement, 0x0105)).message
    assert decoded.replace and decoded.end_of_stream
    refused = Ack(protocol.Result.TOO_LATE_TO_REPLACE, protocol.State.STREAMING, 0, 1000, 700, 0, 5_300_500)
    assert to_wire(refused, 9, 0x0105).hex(" ") == (
        "02 81 02 09 05 05 01 1b 02 01 03 e8 03 01 03 bc 02 01 04 14 e1 50 01 01 01 01 03 55 a5 00")
    assert to_wire(protocol.EmergencyStop(), 0x0106).hex(" ") == "02 0c 03 06 01 01 03 5a 15 00"
