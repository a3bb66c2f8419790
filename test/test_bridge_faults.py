"""The bridge against the simulated machine, through a fault-injecting line (pty_proxy).

One SimMachine runs in real time for the module (rebooted before each test); driver a's pty is
behind a PtyProxy, and a DriverBridge streams a smooth one-second move to it the way the node
does. Each test breaks the line or the driver in one way and checks what the bridge and the
firmware do about it. Waits are bounded only to turn a hang into a failure.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from machine_models.config import load_machine
from motor_driver_bridge.bridge import READY, BridgeSettings, Chunk, DriverBridge
from motor_driver_bridge.driver_config import configure_for
from motor_driver_bridge.protocol import Fault, SetpointBlock, State
from motor_driver_bridge.sim_machine import SimMachine, enable_compile_cache
from pty_proxy import CORRUPT, DROP, PASS, PtyProxy, every, message_of

MACHINE = load_machine("corexy_printer")
INTERVAL_S = 0.001
CHUNK = 50
LEAD_S = 0.3
WAIT_S = 20.0


@pytest.fixture(scope="module")
def machine():
    enable_compile_cache()
    rig = SimMachine(MACHINE, keep_received=True)
    rig.warm_up()
    rig.open_ports()
    rig.start()
    yield rig
    rig.close()


@pytest.fixture
def line(machine, tmp_path):
    """(proxy, connect): the proxy in front of driver a; connect(...) makes a bridge on it."""
    machine.reboot()
    proxy = PtyProxy(machine.ports["a"].path, str(tmp_path / "ttyMC_a"))
    bridges = []

    def connect(configure=None, ready=True) -> Driver:
        bridge = DriverBridge(BridgeSettings("a"), configure or configure_for(MACHINE, "a"), lambda: proxy.link)
        bridges.append(bridge)
        driver = Driver(bridge)
        if ready:
            driver.poll_until(lambda: bridge.state == READY, "the bridge ready")
        return driver

    yield proxy, connect
    for bridge in bridges:
        bridge.close()
    proxy.close()


def move(seconds: float = 1.0, distance: float = 4.0):
    """A smooth move of driver a (rad, rad/s, rad/s^2), at rest at both ends."""
    t = np.arange(round(seconds / INTERVAL_S) + 1) * INTERVAL_S
    w = np.pi / seconds
    return (0.5 * distance * (1 - np.cos(w * t)), 0.5 * distance * w * np.sin(w * t),
            0.5 * distance * w * w * np.cos(w * t))


class Driver:
    """A bridge polled as the node polls it, with everything it produced kept."""

    def __init__(self, bridge: DriverBridge):
        self.bridge = bridge
        self.telemetry = []

    def poll(self) -> None:
        self.telemetry += self.bridge.poll()

    def poll_until(self, condition, what: str, timeout_s: float = WAIT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"gave up waiting for {what}; reports: {list(self.bridge.reports)}")
            self.poll()
            time.sleep(0.005)

    def stream(self, columns, job: str = "job", during=None) -> None:
        """Stream in chunks, each LEAD_S before it is due (as the planner publishes);
        during(k) runs before chunk k goes out."""
        start = time.monotonic() + LEAD_S + 0.05
        total = len(columns[0])
        for k, first in enumerate(range(0, total, CHUNK)):
            part = slice(first, first + CHUNK)
            chunk = Chunk(job, k, start + first * INTERVAL_S, INTERVAL_S, *(c[part] for c in columns),
                          end_of_job=first + CHUNK >= total)
            self.poll_until(lambda: time.monotonic() >= chunk.start_time_s - LEAD_S, f"chunk {k}'s time")
            if during is not None:
                during(k)
            self.bridge.stream_chunk(chunk)

    def samples(self) -> np.ndarray:
        return np.concatenate([batch.samples for batch in self.telemetry])

    def faults(self) -> list:
        return [r for r in self.bridge.reports if not r.recovered]


def at_chunk(number: int, action):
    """A `during` for Driver.stream: action() just before chunk `number` goes out."""
    return lambda k: action() if k == number else None


def received(machine: SimMachine) -> tuple[list[int], np.ndarray]:
    with machine.lock:
        blocks = list(machine.driver("a").received)
    return [start for start, _ in blocks], np.concatenate([p for _, p in blocks]) if blocks else np.zeros(0)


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
    driver.poll_until(lambda: driver.bridge.state == READY, "the bridge ready again")
