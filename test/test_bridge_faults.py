"""The bridge against the simulated machine, through a fault-injecting line (pty_proxy).

Each test breaks the line or the driver in one way and checks what the bridge and the firmware
do about it (the rig: bridge_rig.py). Waits are bounded only to turn a hang into a failure.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from bridge_rig import LEAD_S, MACHINE, at_chunk, line, machine, move, received  # noqa: F401 (fixtures)
from motor_driver_bridge.bridge import FAULTED, READY
from motor_driver_bridge.driver_config import configure_for
from motor_driver_bridge.protocol import Fault, SetpointBlock, State
from pty_proxy import CORRUPT, DROP, PASS, every, message_of


def stay_out_of_service(driver, seconds: float = 1.0) -> None:
    """After a fault the bridge stays FAULTED (no re-enable) until reset() acknowledges it."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        driver.poll()
        assert driver.bridge.state == FAULTED and not driver.bridge.reports[-1].recovered
        time.sleep(0.01)


def test_corrupted_and_dropped_frames_are_repaired_without_losing_or_reordering_setpoints(machine, line):
    proxy, connect = line
    driver = connect()
    lost_blocks = []

    def to_device(index, frame):
        action = CORRUPT if index % 5 == 3 else DROP if index % 7 == 5 else PASS
        if action != PASS and isinstance(message_of(frame), SetpointBlock):
            lost_blocks.append(index)
        return action

    proxy.to_device.rule = to_device
    proxy.to_host.rule = lambda i, frame: CORRUPT if i % 9 == 4 else DROP if i % 13 == 6 else PASS
    columns = move()
    driver.stream(columns)
    driver.poll_until(lambda: driver.bridge.stream is None, "the end of the stream")
    proxy.to_device.rule = proxy.to_host.rule = every(1, PASS)
    stats = driver.bridge.link.stats()
    driver.poll_until(lambda: driver.bridge.link.stats().frames_received > stats.frames_received + 10,
                      "frames after the faulty stretch")
    assert driver.faults() == []
    starts, positions = received(machine)
    assert np.array_equal(positions, columns[0])                # every sample, once, in order
    assert starts == sorted(starts) and starts[0] == 0
    stats = driver.bridge.link.stats()
    with machine.lock:
        driver_rejected = machine.driver("a").endpoint.rejected
    assert proxy.to_device.corrupted > 0 and proxy.to_device.dropped > 0
    assert driver_rejected == proxy.to_device.corrupted         # each corrupted frame counted once
    assert sum(stats.rejected.values()) == proxy.to_host.corrupted
    assert stats.drops == proxy.to_host.dropped + proxy.to_host.corrupted
    assert stats.retransmissions >= len(lost_blocks) > 0        # every lost block went again


def test_a_slow_line_delivers_every_setpoint_and_the_retransmit_timeout_follows_it(machine, line):
    proxy, connect = line
    proxy.to_device.delay_s = proxy.to_host.delay_s = 0.05     # 100 ms round trip
    driver = connect()
    columns = move()
    # the line's 50 ms and the bridge's 100 ms repair margin leave 150 ms of LEAD_S; a loaded
    # CI machine once stalled this process longer, so this test gives the stream more lead
    driver.stream(columns, lead_s=2 * LEAD_S)
    driver.poll_until(lambda: driver.bridge.stream is None, "the end of the stream")
    assert driver.faults() == []
    starts, positions = received(machine)
    assert np.array_equal(positions, columns[0])                # every sample, once, in order
    stats = driver.bridge.link.stats()
    assert stats.latency_min_s >= 0.1
    # a fixed 30 ms timeout would send every frame again, some twice; the timeout learnt from
    # the round trips leaves the ones sent before it was known
    assert stats.retransmissions < 0.2 * stats.frames_sent


def test_a_gap_that_cannot_be_repaired_is_a_fault_and_the_driver_stops(machine, line):
    proxy, connect = line
    driver = connect()

    def lose_block_500(index, frame):
        message = message_of(frame)
        return DROP if isinstance(message, SetpointBlock) and message.start_index == 500 else PASS

    proxy.to_device.rule = lose_block_500
    columns = move()
    driver.stream(columns)
    driver.poll_until(lambda: any("sample 500" in r.reason for r in driver.faults()), "the stream fault")
    assert {r.job_id for r in driver.faults()} == {"job"}     # the driver may see the gap too
    starts, positions = received(machine)
    assert np.array_equal(positions, columns[0][:500])          # nothing stored past the gap
    stay_out_of_service(driver)
    assert driver.bridge.reset()[0]
    driver.poll_until(lambda: driver.bridge.state == READY, "the bridge ready again")
    samples = driver.samples()
    assert np.max(samples["obsv_position"]) < columns[0][500] + 0.1      # it stopped near the gap
    assert driver.bridge.reports[-1].recovered


def test_unplugging_leaves_the_motor_safe_reports_the_fault_and_reconnects(machine, line):
    proxy, connect = line
    driver = connect()
    states = []
    with machine.lock:
        watched = machine.driver("a")

    def state_is(state):
        with machine.lock:
            states.append(watched.state)
        return states[-1] == state

    driver.stream(move(), during=at_chunk(10, proxy.unplug))
    driver.poll_until(lambda: any("link lost" in r.reason for r in driver.faults()), "the lost link")
    assert {r.job_id for r in driver.faults()} == {"job"}     # the setpoint deadline may come first
    driver.poll_until(lambda: state_is(State.DISABLED), "the driver disabled")
    assert State.HOLDING in states                               # it held before it let go
    with machine.lock:
        assert watched.faults & Fault.WATCHDOG_TIMEOUT
    replugged_at = time.monotonic()
    proxy.replug()
    stay_out_of_service(driver)                                  # the port is back: no reconnection alone
    assert driver.bridge.connections == 1 and driver.bridge.link is None
    assert driver.bridge.reset()[0]
    driver.poll_until(lambda: driver.bridge.state == READY, "the reconnection")
    recovered = driver.bridge.reports[-1]
    assert recovered.recovered and "WATCHDOG_TIMEOUT" in recovered.reason
    assert recovered.time_s > replugged_at
    with machine.lock:
        assert watched.state == State.IDLE and watched.faults == 0
    assert driver.bridge.connections == 2


def test_the_watchdog_holds_position_then_disables_when_the_host_falls_silent(machine, line):
    proxy, connect = line
    driver = connect()

    driver.stream(move(), during=at_chunk(8, lambda: setattr(proxy.to_device, "rule", every(1, DROP))))
    driver.poll_until(lambda: any("WATCHDOG_TIMEOUT" in r.reason for r in driver.faults()), "the watchdog")
    driver.poll_until(lambda: driver.bridge.statuses and driver.bridge.statuses[-1].state == State.DISABLED,
                      "the driver disabled")
    states = [s.state for s in driver.bridge.statuses]
    assert states.index(State.HOLDING) < len(states) - 1 and states[-1] == State.DISABLED
    disabled_us = driver.bridge.statuses[-1].driver_time_us   # telemetry of the disabled driver follows
    driver.poll_until(lambda: driver.telemetry and driver.samples()["timestamp_us"][-1] > disabled_us + 50_000,
                      "telemetry after the disable")
    samples = driver.samples()
    moving = np.flatnonzero(samples["maxl_velocity"] != 0)
    held = samples[moving[-1] + 1:]
    target = held["maxl_position"][0]
    holding = np.argmax(held["maxl_position"] != target)     # disabled: the target follows the rotor
    hold, disabled = held[:holding], held[holding + 1:]
    assert len(hold) == pytest.approx(configure_for(MACHINE, "a").hold_time_ms, abs=2)   # 1 ms samples
    assert np.ptp(hold["obsv_position"]) < 0.01                   # the rotor stays where it was
    assert len(disabled) and np.all((disabled["vcc_d"] == 0) & (disabled["vcc_q"] == 0))   # bridges off


def test_an_over_current_disables_the_driver_at_once_and_is_reported(machine, line):
    proxy, connect = line
    # a current loop of the wrong sign (as with a phase wired backwards) runs away at once
    unstable = replace(configure_for(MACHINE, "a"), current_kp=-20.0)
    driver = connect(unstable, ready=False)
    driver.poll_until(lambda: any("OVER_CURRENT" in r.reason for r in driver.faults()), "the over-current")
    tripped = [s for s in driver.bridge.statuses if s.faults & Fault.OVER_CURRENT]
    assert tripped and tripped[0].state == State.DISABLED


def test_a_crc_burst_is_a_fault_that_holds_then_disables(machine, line):
    proxy, connect = line
    driver = connect()
    # three frames in four corrupted: the fourth keeps the watchdog fed, the rest make a burst
    three_in_four = lambda index, frame: PASS if index % 4 == 0 else CORRUPT
    driver.stream(move(), during=at_chunk(2, lambda: setattr(proxy.to_device, "rule", three_in_four)))
    driver.poll_until(lambda: any("CRC_BURST" in r.reason for r in driver.faults()), "the CRC burst")
    driver.poll_until(lambda: any(s.faults & Fault.CRC_BURST and s.state == State.HOLDING
                                  for s in driver.bridge.statuses), "the driver holding")
    proxy.to_device.rule = every(1, PASS)
    stay_out_of_service(driver)
    assert driver.bridge.reset()[0]
    driver.poll_until(lambda: driver.bridge.state == READY, "the bridge ready again")
