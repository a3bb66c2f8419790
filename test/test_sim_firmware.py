"""The simulated drivers' protocol firmware, driven synchronously: host frames in through
SimMachine.feed, the simulator advanced tick by tick with step(), the driver's frames decoded.
No clock and no pty: every figure here is exact simulated time."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from cobs import cobs

from machine_models.config import load_machine
from motor_driver_bridge.driver_config import DriverTuning, configure_for
from motor_driver_bridge.framing import encode_frame
from motor_driver_bridge.protocol import (
    DRIVER_TO_HOST, HEADER, PROTOCOL_MAJOR, PROTOCOL_MINOR, Ack, ClearFaults, Configure, ControlFlag, CurrentCommand,
    Disable, Enable, Fault, GetVersion,
    Halt, Heartbeat, MeasureRL, MessageDecoder, Result, SetpointBlock, SetTelemetry, State, Status, StatusReason,
    Telemetry, Version, to_wire)
from motor_driver_bridge.sim_firmware import SETPOINT_CAPACITY
from motor_driver_bridge.sim_machine import SimMachine, enable_compile_cache

MACHINE = load_machine("corexy_printer")


@pytest.fixture(scope="module")
def rig():
    enable_compile_cache()
    machine = SimMachine(MACHINE, keep_received=True)
    machine.warm_up()
    return machine


class Host:
    """A host on driver `name`: numbered frames out, the driver's frames back, by type."""

    def __init__(self, rig: SimMachine, name: str = "a"):
        rig.reboot()
        self.rig, self.name, self.seq = rig, name, 1
        self.decoder = MessageDecoder(DRIVER_TO_HOST)
        self.frames = []

    def send(self, message, raw: bytes | None = None):
        wire = raw if raw is not None else to_wire(message, self.seq)
        self.seq += 1
        return self.collect(self.rig.feed(self.name, wire))

    def step(self, ticks: int, heartbeats: bool = True):
        """Run ticks, a heartbeat every 10 (the watchdog stays fed unless told otherwise)."""
        for done in range(0, ticks, 10):
            if heartbeats:
                self.send(Heartbeat())
            self.rig.step(min(10, ticks - done))
        driver = self.rig.driver(self.name)
        out = bytes(driver.output)
        driver.output.clear()
        return self.collect(out)

    def collect(self, wire: bytes):
        messages = [f.message for f in self.decoder.feed(wire)]
        self.frames += messages
        return messages

    def of(self, kind) -> list:
        return [m for m in self.frames if isinstance(m, kind)]

    def ready(self, **changes):
        """Handshake, CONFIGURE (with changes), ENABLE."""
        self.send(GetVersion())
        config = replace(configure_for(MACHINE, self.name), **changes)
        assert self.send(config)[0].result == Result.OK
        assert self.send(Enable())[0].state == State.IDLE
        return config


def block(start_index: int, start_time_us: int, positions, end: bool = False) -> SetpointBlock:
    positions = np.asarray(positions, dtype=float)
    return SetpointBlock(start_index, start_time_us + start_index * 1000, 1000, positions,
                         np.zeros(len(positions)), np.zeros(len(positions)), end)


def test_the_handshake_answers_ack_then_version(rig):
    host = Host(rig)
    ack, version = host.send(GetVersion())
    assert isinstance(ack, Ack) and ack.result == Result.OK and ack.faults & Fault.NOT_CONFIGURED
    assert isinstance(version, Version) and version.protocol_major == PROTOCOL_MAJOR
    assert version.max_frame == 1024 and version.setpoint_capacity == SETPOINT_CAPACITY and version.encoder_counts == 16384


def test_configure_chooses_the_current_loop_s_decoupling(rig):
    host = Host(rig)
    _, version = host.send(GetVersion())
    assert (version.protocol_major, version.protocol_minor) == (PROTOCOL_MAJOR, PROTOCOL_MINOR) == (1, 4)
    index = rig.sim.driver_index("a")
    sent = replace(configure_for(MACHINE, "a", DriverTuning(decoupling=False)))
    assert sent.control_flags == ControlFlag.NO_DECOUPLING | ControlFlag.FAULT_LINE and not sent.decoupling
    host.ready(control_flags=sent.control_flags)
    assert rig.sim.settings[index].decoupling is False
    host.send(Disable())
    host.ready()                                       # flags 0: decoupling on
    assert configure_for(MACHINE, "a").control_flags == ControlFlag.FAULT_LINE   # the machine's default
    assert rig.sim.settings[index].decoupling is True
    # the trip the firmware applies is the specification's, 1.25 x the configured limit
    assert rig.sim.settings[index].over_current_a == pytest.approx(1.25 * configure_for(MACHINE, "a").current_limit_a)


def test_commands_are_checked_before_they_run(rig):
    host = Host(rig)
    host.send(GetVersion())
    assert host.send(Enable())[0].result == Result.NOT_CONFIGURED
    too_fast = replace(configure_for(MACHINE, "a"), setpoint_interval_us=500)
    ack = host.send(too_fast)[0]
    assert ack.result == Result.BAD_VALUE and ack.detail == Configure.offset_of("setpoint_interval_us")
    host.ready()
    ack = host.send(CurrentCommand(3.0, 0.0, 1000))[0]                       # above the 2.5 A limit
    assert ack.result == Result.BAD_VALUE and ack.detail == CurrentCommand.offset_of("iq_a")
    assert host.send(MeasureRL(1.0, 6.0, 1.0, 10, 3))[0].result == Result.WRONG_STATE   # not DISABLED


def test_frames_with_a_good_crc_but_a_bad_body_are_nacked_and_bad_frames_are_counted(rig):
    host = Host(rig)
    host.send(GetVersion())
    short = to_wire(Heartbeat(), 7)
    payload = bytearray(cobs.decode(short[:-1]))[:-2] + b"\x00"         # one byte of body too many
    [nack] = host.send(None, raw=encode_frame(bytes(payload)))
    assert nack.result == Result.BAD_LENGTH
    unknown = encode_frame(HEADER.pack(0x3F, 0, 9, 0))
    assert host.send(None, raw=unknown)[0].result == Result.UNKNOWN_TYPE
    assert host.send(None, raw=b"\x05\x01\x02\x03\x00") == []              # fails the CRC: no answer
    assert rig.driver("a").endpoint.rejected == 3


def test_a_stream_is_held_in_order_gaps_and_duplicates_are_refused_and_its_end_reported(rig):
    host = Host(rig)
    host.ready()
    start = rig.sim.time_us + 50_000
    positions = np.linspace(0.0, 0.5, 100)
    assert host.send(block(0, start, positions[:40]))[0].next_sample == 40
    assert host.send(block(60, start, positions[60:]))[0].result == Result.SETPOINT_GAP
    assert host.send(block(20, start, positions[20:40]))[0].result == Result.DUPLICATE
    ack = host.send(block(40, start, positions[40:], end=True))[0]
    assert ack.result == Result.OK and ack.next_sample == 100 and ack.buffer_fill == 100
    host.step(200)
    assert [s.reason for s in host.of(Status)][-2:] == [StatusReason.STATE_CHANGE, StatusReason.STREAM_END]
    assert host.of(Status)[-1].state == State.IDLE
    starts = [first for first, _ in rig.driver("a").received]
    assert starts == [0, 40] and np.array_equal(np.concatenate([p for _, p in rig.driver("a").received]), positions)
    samples = np.concatenate([t.samples for t in host.of(Telemetry)])
    on_grid = (samples["timestamp_us"].astype(np.int64) - start) % 1000 == 0
    due = (samples["timestamp_us"].astype(np.int64) - start) // 1000
    inside = on_grid & (due >= 0) & (due < 100)
    assert np.allclose(samples["maxl_position"][inside], positions[due[inside]])  # the spline passes through them


def test_a_late_block_is_refused(rig):
    host = Host(rig)
    host.ready()
    assert host.send(block(0, rig.sim.time_us, [0.0, 0.1]))[0].result == Result.LATE


@pytest.mark.parametrize("phase_us", [0, 1, 999, 9_500, 9_999])
def test_a_stream_ends_cleanly_wherever_its_last_sample_falls_between_ticks(rig, phase_us):
    host = Host(rig)
    host.ready()
    start = rig.sim.time_us + 20_000 + phase_us
    host.send(block(0, start, np.zeros(37), end=True))
    host.step(80)
    assert rig.driver("a").faults == 0 and rig.driver("a").state == State.IDLE
    assert host.of(Status)[-1].reason == StatusReason.STREAM_END


def test_telemetry_comes_at_the_configured_interval_in_batches(rig):
    host = Host(rig)
    host.ready(telemetry_interval_us=0)
    host.send(SetTelemetry(2500, 5))                     # rounded down to whole 1 ms periods
    host.step(100)
    batches = host.of(Telemetry)
    assert {b.count for b in batches} == {5}
    stamps = np.concatenate([b.samples["timestamp_us"] for b in batches]).astype(np.int64)
    assert np.all(np.diff(stamps) == 2000)
    assert [b.first_sample for b in batches] == list(range(0, 5 * len(batches), 5))


def test_a_silent_host_makes_the_driver_hold_then_disable(rig):
    host = Host(rig)
    config = host.ready()
    host.step(50)
    host.step(config.watchdog_timeout_ms + config.hold_time_ms + 50, heartbeats=False)
    statuses = [(s.state, s.faults & Fault.WATCHDOG_TIMEOUT, s.driver_time_us) for s in host.of(Status)]
    holding = next(t for state, fault, t in statuses if state == State.HOLDING and fault)
    disabled = next(t for state, fault, t in statuses if state == State.DISABLED and fault)
    assert disabled - holding == pytest.approx(config.hold_time_ms * 1000, abs=1000)
    assert host.send(Enable())[0].result == Result.FAULT_ACTIVE
    assert host.send(ClearFaults())[0].result == Result.OK
    assert host.send(Enable())[0].state == State.IDLE


def test_halt_drops_the_stream_and_comes_to_rest(rig):
    host = Host(rig)
    host.ready()
    start = rig.sim.time_us + 10_000
    ramp = np.arange(500) * 0.01                           # 10 rad/s
    host.send(block(0, start, ramp[:62]))
    host.send(block(62, start, ramp[62:124]))
    host.step(80)
    ack = host.send(Halt())[0]
    assert ack.next_sample == 0 and ack.state == State.STOPPING
    host.step(100)
    assert rig.driver("a").state == State.IDLE
    samples = np.concatenate([t.samples for t in host.of(Telemetry)])
    assert abs(samples["maxl_velocity"][-1]) == 0.0 and samples["maxl_position"][-1] < ramp[123]
