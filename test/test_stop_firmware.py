"""Protocol 1.2 on the simulated firmware, driven synchronously (SimMachine.feed and step, as in
test_sim_firmware.py): replacement of held setpoints, ESTOP, HOLD_ON_FAULT on the gravity-loaded
Z of the printer. Every figure is exact simulated time; Z's drift is the true axis position."""
from __future__ import annotations

import numpy as np
import pytest

from machine_models.config import load_machine
from motor_driver_bridge.protocol import (
    ClearFaults, ControlFlag, Disable, EmergencyStop, Enable, Fault, Result, SetpointBlock, State, Telemetry)
from motor_driver_bridge.sim_machine import SimMachine, enable_compile_cache
from test_sim_firmware import Host, block

MACHINE = load_machine("corexy_printer")
Z_AXIS = MACHINE.axis_names.index("z")
Z_DRIFT_M = 1e-4


@pytest.fixture(scope="module")
def rig():
    enable_compile_cache()
    machine = SimMachine(MACHINE, keep_received=True)
    machine.warm_up()
    return machine


def z_position(rig) -> float:
    return float(rig.sim.truth()["axis_position"][Z_AXIS])


def time_to_rest(samples: np.ndarray, speed_rad_s: float, window: int = 10) -> float:
    """Driver time (s) from which the observed position's mean speed over every window of
    samples stays below speed_rad_s (a mean: the observer's speed jitters by the encoder's step)."""
    position, stamps = samples["obsv_position"], samples["timestamp_us"] * 1e-6
    speed = np.abs(position[window:] - position[:-window]) / (stamps[window:] - stamps[:-window])
    moving = np.flatnonzero(speed >= speed_rad_s)
    return float(stamps[0] if not len(moving) else stamps[moving[-1] + window])


def replacement(start_index: int, epoch_us: int, positions, end: bool = False) -> SetpointBlock:
    positions = np.asarray(positions, dtype=float)
    return SetpointBlock(start_index, epoch_us + start_index * 1000, 1000, positions, np.zeros(len(positions)),
                         np.zeros(len(positions)), end, replace=True)


def test_the_printer_z_is_the_gravity_loaded_actuator_and_its_driver_holds_on_fault():
    assert MACHINE.gravity_loaded == ("z",)
    assert load_machine("cartesian_mill").gravity_loaded == ("z",)


def test_a_replacement_drops_the_held_samples_from_its_start_and_the_driver_follows_it(rig):
    host = Host(rig)
    host.ready()
    epoch = rig.sim.time_us + 10_000
    ramp = np.arange(400) * 0.01                        # 10 rad/s, held up to sample 399
    for first in range(0, 400, 50):
        assert host.send(block(first, epoch, ramp[first:first + 50]))[0].result == Result.OK
    host.step(60)                                       # executing sample ~50
    rest = np.full(50, ramp[150])                       # from sample 151: stay where sample 150 is
    ack = host.send(replacement(151, epoch, rest, end=True))[0]
    assert ack.result == Result.OK and ack.next_sample == 201
    host.step(300)
    samples = np.concatenate([t.samples for t in host.of(Telemetry)])
    assert rig.driver("a").state == State.IDLE            # the replacement's end ended the stream
    assert np.max(samples["maxl_position"]) == pytest.approx(ramp[150], abs=2e-3)
    assert samples["maxl_position"][-1] == pytest.approx(ramp[150], abs=1e-9)


def test_a_replacement_of_the_sample_executing_now_or_earlier_is_refused(rig):
    host = Host(rig)
    host.ready()
    epoch = rig.sim.time_us + 10_000
    ramp = np.arange(200) * 0.01
    for first in range(0, 200, 50):
        host.send(block(first, epoch, ramp[first:first + 50]))
    host.step(70)                                        # sample 60 is due now
    executing = (rig.sim.time_us - epoch) // 1000
    for start in (executing - 10, executing):
        ack = host.send(replacement(start, epoch, np.zeros(10)))[0]
        assert ack.result == Result.TOO_LATE_TO_REPLACE
        assert ack.next_sample == 200                       # nothing was dropped
    assert host.send(replacement(250, epoch, np.zeros(10)))[0].result == Result.SETPOINT_GAP
    assert host.send(replacement(executing + 5, epoch, ramp[executing + 5:executing + 15]))[0].result == Result.OK


def test_estop_holds_where_the_rotor_is_at_once_and_only_clearing_brings_it_back(rig):
    host = Host(rig)
    host.ready()
    epoch = rig.sim.time_us + 10_000
    ramp = np.arange(1000) * 0.02                       # 20 rad/s
    for first in range(0, 1000, 50):
        host.send(block(first, epoch, ramp[first:first + 50]))
    host.step(300)
    ack = host.send(EmergencyStop())[0]
    assert ack.result == Result.OK and ack.next_sample == 0 and ack.faults & Fault.EMERGENCY_STOP
    stopped_us = rig.sim.time_us
    host.step(200)
    samples = np.concatenate([t.samples for t in host.of(Telemetry)])
    after = samples[samples["timestamp_us"] >= stopped_us]
    # from 20 rad/s (0.1 m/s of belt): at rest, below 1 mm/s, within 50 ms; a HALT ramp at
    # the configured deceleration would take longer
    assert time_to_rest(after, 1e-3 * abs(MACHINE.rads_per_m[0])) - stopped_us * 1e-6 < 0.05
    assert rig.driver("a").state == State.HOLDING
    assert host.send(Enable())[0].result == Result.FAULT_ACTIVE
    assert host.send(block(0, rig.sim.time_us + 10_000, np.zeros(5)))[0].result == Result.FAULT_ACTIVE
    assert host.send(ClearFaults())[0].state == State.IDLE     # holding the same position
    assert host.send(Enable())[0].result == Result.OK


def watchdog_hold_drift(rig, flags: int) -> tuple[float, State]:
    host = Host(rig, "z")
    config = host.ready(control_flags=flags)
    host.step(300)                                      # settled, holding against gravity
    before = z_position(rig)
    host.step(config.watchdog_timeout_ms + config.hold_time_ms + 1500, heartbeats=False)
    return abs(z_position(rig) - before), rig.driver("z").state


def test_the_z_driver_holds_after_a_watchdog_fault_until_it_is_released(rig):
    drift, state = watchdog_hold_drift(rig, int(ControlFlag.HOLD_ON_FAULT))
    assert state == State.HOLDING and drift < Z_DRIFT_M
    host = Host.__new__(Host)                            # the same session: release it explicitly
    host.rig, host.name, host.seq, host.frames = rig, "z", 1000, []
    from motor_driver_bridge.protocol import DRIVER_TO_HOST, MessageDecoder
    host.decoder = MessageDecoder(DRIVER_TO_HOST)
    before = z_position(rig)
    assert host.send(Disable())[0].state == State.DISABLED
    host.step(300, heartbeats=False)
    assert z_position(rig) < before - 1e-3                 # released, the bed falls: the hold was real


def test_without_hold_on_fault_the_z_bed_falls_after_the_hold_time(rig):
    drift, state = watchdog_hold_drift(rig, 0)
    assert state == State.DISABLED and drift > 1e-3


def test_a_braked_z_may_let_go_after_its_hold_time_the_brake_holds_it_and_enable_frees_it(rig):
    drift, state = watchdog_hold_drift(rig, int(ControlFlag.BRAKE))
    assert state == State.DISABLED and drift < Z_DRIFT_M          # disabled, on its brake
    host = Host.__new__(Host)
    host.rig, host.name, host.seq, host.frames = rig, "z", 2000, []
    from motor_driver_bridge.protocol import DRIVER_TO_HOST, MessageDecoder
    host.decoder = MessageDecoder(DRIVER_TO_HOST)
    assert host.send(ClearFaults())[0].result == Result.OK
    assert host.send(Enable())[0].state == State.IDLE               # the brake lets go, the loop holds
    before = z_position(rig)
    host.step(500)
    assert abs(z_position(rig) - before) < Z_DRIFT_M


def test_brakes_come_from_the_machine_config_and_a_braked_gravity_axis_needs_no_hold_on_fault():
    from machine_models.config import machine_from_parameters
    from motor_driver_bridge.driver_config import configure_for
    braked = machine_from_parameters({**MACHINE.parameters, "machine.brakes": ["z"]})
    assert braked.brakes == ("z",) and braked.gravity_loaded == ("z",)
    flags = configure_for(braked, "z").control_flags
    assert flags & ControlFlag.BRAKE and not flags & ControlFlag.HOLD_ON_FAULT
    assert configure_for(MACHINE, "z").control_flags & ControlFlag.HOLD_ON_FAULT
    none = machine_from_parameters({**MACHINE.parameters, "machine.gravity_loaded_actuators": []})
    assert none.gravity_loaded == ()
    with pytest.raises(ValueError, match="machine.brakes: q not in actuator_names"):
        machine_from_parameters({**MACHINE.parameters, "machine.brakes": ["q"]})


def test_every_driver_is_on_the_fault_line_unless_the_machine_config_says_otherwise():
    from machine_models.config import machine_from_parameters
    from motor_driver_bridge.driver_config import configure_for
    assert MACHINE.fault_line == tuple(MACHINE.actuator_names)
    assert all(configure_for(MACHINE, name).control_flags & ControlFlag.FAULT_LINE for name in MACHINE.actuator_names)
    apart = machine_from_parameters({**MACHINE.parameters, "machine.fault_line": ["a", "b"]})
    assert configure_for(apart, "a").control_flags & ControlFlag.FAULT_LINE
    assert not configure_for(apart, "e").control_flags & ControlFlag.FAULT_LINE
    with pytest.raises(ValueError, match="machine.fault_line: q not in actuator_names"):
        machine_from_parameters({**MACHINE.parameters, "machine.fault_line": ["q"]})
