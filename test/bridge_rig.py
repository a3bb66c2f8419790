"""The rig of the bridge tests: one SimMachine in real time for a test module (rebooted before
each test), driver a's pty behind a PtyProxy, and a DriverBridge polled as the node polls it."""
from __future__ import annotations

import time

import numpy as np
import pytest

from machine_models.config import load_machine
from motor_driver_bridge.bridge import READY, BridgeSettings, Chunk, DriverBridge
from motor_driver_bridge.driver_config import configure_for
from motor_driver_bridge.sim_machine import SimMachine, enable_compile_cache
from pty_proxy import PtyProxy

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

    def stream(self, columns, job: str = "job", during=None, lead_s: float = LEAD_S) -> None:
        """Stream in chunks, each lead_s before it is due (as the planner publishes);
        during(k) runs before chunk k goes out."""
        start = time.monotonic() + lead_s + 0.05
        total = len(columns[0])
        for k, first in enumerate(range(0, total, CHUNK)):
            part = slice(first, first + CHUNK)
            chunk = Chunk(job, k, start + first * INTERVAL_S, INTERVAL_S, *(c[part] for c in columns),
                          end_of_job=first + CHUNK >= total)
            self.poll_until(lambda: time.monotonic() >= chunk.start_time_s - lead_s, f"chunk {k}'s time")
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
