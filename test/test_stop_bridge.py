"""Safe stops of the printer's gravity-loaded Z through a fault-injecting line (pty_proxy), on
the simulated machine in real time: every hold-then-disable path leaves Z where it stopped,
no fault re-enables the driver before a reset, an emergency stop holds at once, a replacement
stops a motion that has a second of setpoints buffered, stale setpoints are refused.

Figures come from the simulator's true Z position and the driver's telemetry. Waits are
bounded only to turn a hang into a failure. The detection and stop times are printed (pytest -s).
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from bridge_rig import INTERVAL_S, WAIT_S, Driver
from machine_models.config import load_machine
from motor_driver_bridge.bridge import FAULTED, READY, BridgeSettings, Chunk, DriverBridge
from motor_driver_bridge.driver_config import configure_for
from motor_driver_bridge.protocol import ControlFlag, Fault, SetpointBlock, State
from motor_driver_bridge.sim_machine import SimMachine, enable_compile_cache
from pty_proxy import DROP, PASS, PtyProxy, every, message_of

MACHINE = load_machine("corexy_printer")
Z = MACHINE.axis_names.index("z")
Z_RAD_PER_M = float(MACHINE.rads_per_m[MACHINE.actuator_names.index("z")])
Z_DRIFT_M = 1e-4            # issue 9: Z never moves more than 0.1 mm without a command
REST_M_S = 1e-3             # at rest: below 1 mm/s
CHUNK = 50
LEAD_S = 1.0                # a second of setpoints buffered in the driver, as the run's planner leads
WATCH_S = 1.5               # beyond watchdog (0.25 s) + hold time (0.5 s): a driver that lets go shows it


@pytest.fixture(scope="module")
def machine():
    enable_compile_cache()
    rig = SimMachine(MACHINE, keep_received=True, hold_until_enabled=("z",))
    rig.warm_up()
    rig.open_ports()
    rig.start()
    yield rig
    rig.close()


@pytest.fixture
def z_line(machine, tmp_path):
    """(proxy, bridge driver): driver z behind a PtyProxy, its bridge ready."""
    machine.reboot()
    proxy = PtyProxy(machine.ports["z"].path, str(tmp_path / "ttyMC_z"))
    configure = configure_for(MACHINE, "z")
    assert configure.control_flags & ControlFlag.HOLD_ON_FAULT
    bridge = DriverBridge(BridgeSettings("z", holds_on_fault=True), configure, lambda: proxy.link)
    driver = Driver(bridge)
    driver.poll_until(lambda: bridge.state == READY, "the bridge ready")
    yield proxy, driver
    bridge.close()
    proxy.close()


class Watch:
    """The true Z and the driver's state, sampled while the bridge is polled."""

    def __init__(self, machine: SimMachine, driver: Driver):
        self.machine, self.driver = machine, driver
        self.times, self.z, self.states = [], [], []
        self.fault_index = 0

    def mark(self) -> bool:
        """The fault happens now (True, so that a stream's during() stops the stream)."""
        self.sample()
        self.fault_index = len(self.times) - 1
        return True

    def sample(self) -> None:
        with self.machine.lock:
            z = float(self.machine.sim.truth()["axis_position"][Z])
            state = self.machine.driver("z").state
        self.times.append(time.monotonic())
        self.z.append(z)
        self.states.append(state)

    def poll_for(self, seconds: float, polling: bool = True) -> None:
        """Sample for seconds, polling the bridge (not once it was closed: it would start anew)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if polling:
                self.driver.poll()
            self.sample()
            time.sleep(0.005)

    def until(self, condition, what: str) -> None:
        end = time.monotonic() + WAIT_S
        while not condition():
            assert time.monotonic() < end, f"gave up waiting for {what}"
            self.driver.poll()
            self.sample()
            time.sleep(0.005)

    def first_stopped(self) -> int:
        """Index of the first sample after the fault in which the driver no longer follows setpoints."""
        return next(k for k in range(self.fault_index, len(self.states))
                    if self.states[k] in (State.HOLDING, State.IDLE))

    def drift_after(self, k: int) -> float:
        return float(np.max(np.abs(np.asarray(self.z[k:]) - self.z[k])))

    def at_rest_after(self, t0: float) -> float:
        """Seconds from t0 until Z's speed (over 20 ms) stays below REST_M_S."""
        t, z = np.asarray(self.times), np.asarray(self.z)
        later = t >= t0
        t, z = t[later], z[later]
        step = max(1, int(round(0.02 / max(np.median(np.diff(t)), 1e-4))))
        speed = np.abs(z[step:] - z[:-step]) / (t[step:] - t[:-step])
        moving = np.flatnonzero(speed >= REST_M_S)
        return float((t[moving[-1] + step] if len(moving) else t[0]) - t0)


def z_move(seconds: float = 3.0, distance_m: float = 0.01):
    """A smooth Z move up (rad, rad/s, rad/s^2), at rest at both ends."""
    t = np.arange(round(seconds / INTERVAL_S) + 1) * INTERVAL_S
    w, half = np.pi / seconds, 0.5 * distance_m * Z_RAD_PER_M
    return half * (1 - np.cos(w * t)), half * w * np.sin(w * t), half * w * w * np.cos(w * t)


def stop_profile(columns, first: int, samples: int):
    """A constant deceleration from the move's state at sample `first` to rest `samples` later."""
    p0, v0 = columns[0][first], columns[1][first]
    decel = v0 / (samples * INTERVAL_S)
    t = np.arange(1, samples + 1) * INTERVAL_S
    accelerations = np.full(samples + 1, -decel)
    accelerations[-1] = 0.0
    return (np.concatenate([[p0], p0 + v0 * t - 0.5 * decel * t * t]), np.concatenate([[v0], v0 - decel * t]),
            accelerations)


def stream(watch: Watch, columns, job: str = "job", chunks: int | None = None, during=None) -> float:
    """Stream chunks LEAD_S before they are due (the run's planner lead); chunks: stop after
    that many (no end of job). during(k) runs before chunk k. Returns the stream's start time."""
    start = time.monotonic() + LEAD_S + 0.05
    total = len(columns[0])
    for k, first in enumerate(range(0, total, CHUNK)):
        if chunks is not None and k >= chunks:
            break
        part = slice(first, first + CHUNK)
        chunk = Chunk(job, k, start + first * INTERVAL_S, INTERVAL_S, *(c[part] for c in columns),
                      end_of_job=first + CHUNK >= total)
        watch.until(lambda: time.monotonic() >= chunk.start_time_s - LEAD_S, f"chunk {k}'s time")
        if during is not None and during(k):
            return start
        watch.driver.bridge.stream_chunk(chunk)
    return start


def faulted_and_holding(watch: Watch, cause: str) -> None:
    """Z held where it stopped for WATCH_S, never disabled, the bridge never ready alone."""
    watch.until(lambda: watch.states[-1] in (State.HOLDING, State.IDLE) and watch.driver.bridge.state == FAULTED,
                f"the stop after {cause}")
    stopped = watch.first_stopped()
    watch.poll_for(WATCH_S)
    drift = watch.drift_after(stopped)
    print(f"\n{cause}: Z drift {drift * 1e3:.4f} mm over {watch.times[-1] - watch.times[stopped]:.2f} s")
    assert drift < Z_DRIFT_M
    assert State.DISABLED not in watch.states[stopped:]
    assert watch.driver.bridge.state == FAULTED and all(not r.recovered for r in watch.driver.bridge.reports)


def test_the_watchdog_holds_z_for_good(machine, z_line):
    proxy, driver = z_line
    watch = Watch(machine, driver)
    def silence(k):
        if k == 30:
            proxy.to_device.rule = every(1, DROP)
            return watch.mark()
        return False

    stream(watch, z_move(), during=silence)
    faulted_and_holding(watch, "watchdog")
    assert watch.states[-1] == State.HOLDING
    with machine.lock:
        assert machine.driver("z").faults & Fault.WATCHDOG_TIMEOUT


def test_a_setpoint_gap_holds_z_for_good(machine, z_line):
    proxy, driver = z_line
    watch = Watch(machine, driver)
    stream(watch, z_move(), chunks=30)               # the planner stops sending mid-move
    watch.mark()
    watch.until(lambda: any("SETPOINT_GAP" in r.reason for r in driver.faults()), "the setpoint gap")
    faulted_and_holding(watch, "setpoint gap")
    assert watch.states[-1] == State.HOLDING


def test_a_lost_link_is_noticed_by_the_port_and_z_holds(machine, z_line):
    proxy, driver = z_line
    watch = Watch(machine, driver)
    stream(watch, z_move(), during=lambda k: k == 30 and (proxy.unplug() or watch.mark()))
    watch.until(lambda: any("link lost" in r.reason for r in driver.faults()), "the lost link")
    lost = next(r for r in driver.faults() if "link lost" in r.reason)
    detection_s = lost.time_s - proxy.unplugged_at
    print(f"\nlink loss detected after {detection_s * 1e3:.1f} ms: {lost.reason}")
    assert "port closed" in lost.reason                   # by the failing read, not the 0.5 s timeout
    assert detection_s < driver.bridge.settings.link.link_timeout_s
    faulted_and_holding(watch, "link loss")
    proxy.replug()
    watch.poll_for(0.5)
    assert driver.bridge.link is None and driver.bridge.state == FAULTED   # no reconnection alone


def test_closing_the_bridge_halts_and_z_then_holds(machine, z_line):
    proxy, driver = z_line
    watch = Watch(machine, driver)
    stream(watch, z_move(), during=lambda k: k == 30 and (driver.bridge.close() or watch.mark()))
    watch.poll_for(0.3, polling=False)
    stopped = watch.first_stopped()
    watch.poll_for(WATCH_S, polling=False)
    drift = watch.drift_after(stopped)
    print(f"\nbridge closed: Z drift {drift * 1e3:.4f} mm")
    assert drift < Z_DRIFT_M and State.DISABLED not in watch.states[stopped:]
    assert watch.states[-1] == State.HOLDING                     # the watchdog, then HOLD_ON_FAULT


def test_a_peer_driver_that_halted_by_itself_halts_this_one_at_once_and_nothing_else_does(machine, z_line):
    proxy, driver = z_line
    bridge = driver.bridge
    watch = Watch(machine, driver)
    peer = {"job_id": "job", "kind": "fault", "node": "driver_bridge_a"}
    ignored = []

    def peer_halts_at(k):
        if k != 30:
            return False
        # none of these halt: this motor's own report, the planner's liveness fault (it halts on
        # the path itself), the run layer's (no kind), another job's
        ignored.extend(bridge.halt_with_peer(*case, "not this") for case in (
            ("z", peer), ("a", {**peer, "kind": "liveness"}), ("a", {"job_id": "job"}),
            ("a", {**peer, "job_id": "other"})))
        assert bridge.stream is not None
        watch.mark()
        return not bridge.halt_with_peer("a", peer, "motor a halted: planner silent")

    stream(watch, z_move(), during=peer_halts_at)
    assert ignored == [False] * 4
    watch.poll_for(0.4)
    rest_s = watch.at_rest_after(watch.times[watch.fault_index])
    stopped = watch.first_stopped()
    print(f"\npeer halt: at rest {rest_s * 1e3:.0f} ms after it")
    assert rest_s < 0.1 and watch.drift_after(stopped) < Z_DRIFT_M
    assert bridge.state == READY and driver.faults() == []      # its peer's fault, not its own
    refused = bridge.refused_chunks
    bridge.stream_chunk(Chunk("job", 31, time.monotonic() + LEAD_S, INTERVAL_S, *(np.zeros(CHUNK),) * 3))
    assert bridge.refused_chunks == refused + 1                   # the job's later setpoints are refused


def test_an_emergency_stop_holds_at_once_and_only_a_reset_brings_z_back(machine, z_line):
    proxy, driver = z_line
    watch = Watch(machine, driver)
    stopped_at = []
    stream(watch, z_move(), during=lambda k: k == 35 and (stopped_at.append(time.monotonic())
                                                                    or driver.bridge.estop() or watch.mark()))
    faulted_and_holding(watch, "emergency stop")
    rest_s = watch.at_rest_after(stopped_at[0])
    print(f"emergency stop: at rest {rest_s * 1e3:.0f} ms after the command")
    assert rest_s < 0.25
    assert watch.states[-1] == State.HOLDING and "emergency stop" in driver.bridge.service_state()
    # stale work: the stopped job and any new job are refused until the reset
    before = len(machine.driver("z").received)
    driver.bridge.stream_chunk(Chunk("job", 21, time.monotonic() + 0.5, INTERVAL_S, *(c[:CHUNK] for c in z_move())))
    driver.bridge.stream_chunk(Chunk("next", 0, time.monotonic() + 0.5, INTERVAL_S, *(c[:CHUNK] for c in z_move())))
    watch.poll_for(0.2)
    assert len(machine.driver("z").received) == before and driver.bridge.refused_chunks >= 1
    assert driver.bridge.state == FAULTED
    held = watch.z[-1]
    assert driver.bridge.reset()[0]
    watch.until(lambda: driver.bridge.state == READY, "ready after the reset")
    watch.poll_for(0.3)
    assert abs(watch.z[-1] - held) < Z_DRIFT_M                   # back in service without a drop
    assert watch.states[-1] == State.IDLE and driver.bridge.reports[-1].recovered


def test_a_release_lets_the_held_z_go_and_a_reset_sets_it_up_from_scratch(machine, z_line):
    proxy, driver = z_line
    watch = Watch(machine, driver)
    driver.bridge.estop()
    watch.poll_for(0.3)
    assert watch.states[-1] == State.HOLDING
    assert driver.bridge.release_hold()[0]
    watch.poll_for(0.3)
    assert watch.states[-1] == State.DISABLED and watch.z[0] - watch.z[-1] > 1e-3     # the bed fell
    assert driver.bridge.reset()[0]
    watch.until(lambda: driver.bridge.state == READY, "ready after the reset")


def test_a_replacement_stops_a_move_within_250_ms_with_a_second_buffered(machine, z_line):
    proxy, driver = z_line
    proxy.to_device.rule = lambda index, frame: DROP if index % 7 == 5 else PASS    # a lossy line
    watch = Watch(machine, driver)
    columns = z_move(seconds=3.0, distance_m=0.02)
    sent = []

    def replace_at(k):
        if k != 30:
            return False
        now = time.monotonic()
        stream_start = driver.bridge.stream.start_time_s
        first = int(np.ceil((now + 0.12 - stream_start) / INTERVAL_S))          # 120 ms ahead: room to repair
        positions, velocities, accelerations = stop_profile(columns, first, 80)   # at rest 80 ms later
        sent.append((now, first, positions))
        driver.bridge.stream_chunk(Chunk("job", 30, stream_start + first * INTERVAL_S, INTERVAL_S, positions[:50],
                                         velocities[:50], accelerations[:50], replace=True))
        driver.bridge.stream_chunk(Chunk("job", 31, stream_start + (first + 50) * INTERVAL_S, INTERVAL_S,
                                         positions[50:], velocities[50:], accelerations[50:], end_of_job=True))
        return True

    start = stream(watch, columns, during=replace_at)
    sent_at, first, positions = sent[0]
    buffered_s = start + 30 * CHUNK * INTERVAL_S - sent_at        # sent before the replacement, not yet due
    watch.until(lambda: driver.bridge.stream is None, "the end of the replaced stream")
    watch.poll_for(0.3)
    rest_s = watch.at_rest_after(sent_at)
    print(f"\nreplacement: at rest {rest_s * 1e3:.0f} ms after it was sent ({buffered_s:.2f} s were buffered)")
    assert buffered_s > 0.9
    assert driver.faults() == []
    assert rest_s < 0.25
    with machine.lock:
        blocks = list(machine.driver("z").received)
    held = np.zeros(0)
    for start, block_positions in blocks:                      # what the driver holds, replacement applied
        held = np.concatenate([held[:start], block_positions])
    assert np.array_equal(held, np.concatenate([columns[0][:first], positions]))
    assert abs(watch.z[-1] * Z_RAD_PER_M - positions[-1]) < 0.01      # it stopped where the replacement ends


def test_a_replacement_that_arrives_late_loses_its_first_samples_not_the_job(machine, z_line):
    """A halt re-timed 20 ms ahead (the planner or the computer was slow) is inside the bridge's
    min_lead_s: its first samples are dropped and the rest replaces, the stop goes on, no fault."""
    _, driver = z_line
    watch = Watch(machine, driver)
    columns = z_move(seconds=3.0, distance_m=0.02)
    sent = []

    def replace_at(k):
        if k != 30:
            return False
        stream_start = driver.bridge.stream.start_time_s
        first = int(np.ceil((time.monotonic() + 0.02 - stream_start) / INTERVAL_S))     # 20 ms ahead: late
        positions, velocities, accelerations = stop_profile(columns, first, 150)
        sent.append((first, positions))
        driver.bridge.stream_chunk(Chunk("job", 30, stream_start + first * INTERVAL_S, INTERVAL_S, positions,
                                         velocities, accelerations, replace=True, end_of_job=True))
        return True

    stream(watch, columns, during=replace_at)
    first, positions = sent[0]
    watch.until(lambda: driver.bridge.stream is None, "the end of the replaced stream")
    watch.poll_for(0.3)
    assert driver.faults() == []
    assert driver.bridge.late_replacements == 1
    with machine.lock:
        blocks = list(machine.driver("z").received)
    held, replaced_from = np.zeros(0), None
    for start, block_positions in blocks:
        if start < len(held) and replaced_from is None:
            replaced_from = start                                   # the block that replaces
        held = np.concatenate([held[:start], block_positions])
    dropped = replaced_from - first
    print(f"\nlate replacement: its first {dropped} samples dropped")
    assert 1 <= dropped < len(positions)
    shift = columns[0][replaced_from] - positions[dropped]       # continues from the position sent there
    assert np.allclose(held, np.concatenate([columns[0][:replaced_from], positions[dropped:] + shift]))
    assert abs(watch.z[-1] * Z_RAD_PER_M - (positions[-1] + shift)) < 0.01


def test_a_braked_z_is_disabled_when_the_bridge_closes_and_its_brake_holds_it(machine, tmp_path):
    from machine_models.config import machine_from_parameters
    machine.reboot()
    braked = machine_from_parameters({**MACHINE.parameters, "machine.brakes": ["z"]})
    proxy = PtyProxy(machine.ports["z"].path, str(tmp_path / "ttyMC_z"))
    configure = configure_for(braked, "z")
    assert configure.control_flags & ControlFlag.BRAKE
    bridge = DriverBridge(BridgeSettings("z", holds_on_fault=False), configure, lambda: proxy.link)
    driver = Driver(bridge)
    try:
        driver.poll_until(lambda: bridge.state == READY, "the bridge ready")
        watch = Watch(machine, driver)
        stream(watch, z_move(), during=lambda k: k == 30 and (bridge.close() or watch.mark()))
        watch.poll_for(0.3, polling=False)
        assert watch.states[-1] == State.DISABLED                    # halted, then disabled: on its brake
        disabled = next(k for k in range(watch.fault_index, len(watch.states)) if watch.states[k] == State.DISABLED)
        watch.poll_for(WATCH_S, polling=False)
        drift = watch.drift_after(disabled)
        print(f"\nbraked Z, bridge closed: drift {drift * 1e3:.4f} mm while disabled")
        assert drift < Z_DRIFT_M
    finally:
        bridge.close()
        proxy.close()
