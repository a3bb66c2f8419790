"""The simulated machine behind pseudo-terminals: ONE MachineSimulator for the whole machine (a
CoreXY couples its motors) and one SimulatedDriver per actuator, each on a pty of its own that a
bridge opens exactly as it would open a serial port.

The loop thread keeps the simulator in step with the wall clock: it serves the ptys while it
waits, and advances the simulator by one chunk of position ticks whenever the driver clock
(microseconds since the machine booted) has passed the end of the next chunk. So the physics
runs one chunk behind the clock the drivers stamp their frames with, and every command acts at
the simulator's present time. When the computer is too busy for that (the simulator is a
process among many; a real driver is not), the physics falls behind; it then advances by what
it lags, up to CATCH_UP_TICKS at once, which costs far less per tick than chunk after chunk,
so a stall is made good within a few chunks instead of piling up. step() runs the same ticks synchronously, as fast as the
simulator goes, for tests that drive the firmware without a clock of their own.

hold_until_enabled names drivers whose first ENABLE starts the physics: until then the machine
keeps still while the driver clock runs (the simulator then starts at that clock's time). A
powered-down printer's bed rests on its frame; the simulator has no end stops, so a Z axis
whose driver is not enabled yet would fall from the first tick.
"""
from __future__ import annotations

import errno
import os
import select
import termios
import threading
import time
from dataclasses import dataclass

from machine_models.config import MachineConfig
from motor_driver_bridge.device_side import PtyPair, open_pty
from motor_driver_bridge.protocol import State
from motor_driver_bridge.sim_firmware import SETPOINT_CAPACITY, SimulatedDriver
from motor_driver_bridge.sim_ports import clear_port_dir, publish_ports
from motor_driver_bridge.simulation import MachineSimulator, SimulationOptions

DEFAULT_COMPILE_CACHE = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
                                     "motion_control", "jax")
HELD_POLL_S = 0.01           # how often a still machine looks for its drivers' first ENABLE
MAX_PENDING_BYTES = 1 << 18   # per port, some 3 s of telemetry: beyond this (nobody reads) new frames are dropped
READ_SIZE = 4096
CATCH_UP_TICKS = 100         # the most position ticks one advance makes good when behind


def enable_compile_cache(directory: str = DEFAULT_COMPILE_CACHE) -> None:
    """Keep JAX's compiled loops on disk: the simulator's first compilation takes some 15 s,
    loading it a second or two, and every sim_machine start (every run, every test) needs it."""
    import jax
    os.makedirs(directory, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", directory)


@dataclass
class LoopStats:
    chunks: int = 0
    busy_s: float = 0.0          # wall time spent advancing the simulator
    lag_us: int = 0              # how far the simulator was behind the driver clock after the latest advance
    max_lag_us: int = 0          # furthest the simulator fell behind the driver clock
    max_advance_s: float = 0.0   # the longest single advance
    dropped_bytes: int = 0       # driver output nobody read (port not open on the host side)


class SimMachine:
    def __init__(self, machine: MachineConfig, options: SimulationOptions | None = None, seed: int = 0,
                 capacity: int = SETPOINT_CAPACITY, keep_received: bool = False,
                 hold_until_enabled: tuple[str, ...] = ()):
        self.machine = machine
        self.seed = seed
        self.sim = MachineSimulator(machine, options, seed)
        self.drivers = [SimulatedDriver(self.sim, k, capacity, keep_received) for k in range(self.sim.n_drivers)]
        self.lock = threading.RLock()
        self.hold_until_enabled = tuple(hold_until_enabled)
        self._held = set(self.hold_until_enabled)
        self.stats = LoopStats()
        self.ports: dict[str, PtyPair] = {}
        self._boot_time = time.monotonic()
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._thread: threading.Thread | None = None

    def driver(self, name: str) -> SimulatedDriver:
        return self.drivers[self.sim.driver_index(name)]

    # ---- set-up --------------------------------------------------------------------------

    def warm_up(self) -> None:
        """Compile the simulator's loops now rather than on the first command, then boot."""
        self.sim.advance(ticks=self.sim.options.chunk_ticks)
        self.reboot()

    def reboot(self) -> None:
        """Power-cycle every driver: machine at rest at its start, driver clock back to 0."""
        with self.lock:
            self.sim.reset(self.seed)
            for driver in self.drivers:
                driver.output.clear()
                driver.boot()
            for pair in self.ports.values():
                termios.tcflush(pair.master_fd, termios.TCOFLUSH)   # nor is anything sent before
            self._boot_time = time.monotonic()
            self._held = set(self.hold_until_enabled)

    def open_ports(self, port_dir: str | None = None) -> dict[str, str]:
        """One pty per driver; with port_dir, also its symlinks and ports.yaml (sim_ports)."""
        if port_dir:
            clear_port_dir(port_dir)
        for driver in self.drivers:
            pair = open_pty()
            os.set_blocking(pair.master_fd, False)
            self.ports[driver.name] = pair
        paths = {name: pair.path for name, pair in self.ports.items()}
        if port_dir:
            publish_ports(port_dir, paths, self.machine.name)
        return paths

    def start(self) -> SimMachine:
        self._thread = threading.Thread(target=self._run, name="sim-machine", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join()
        for pair in self.ports.values():
            pair.close()
        self.ports.clear()
        os.close(self._wake_r)
        os.close(self._wake_w)

    # ---- the driver clock ----------------------------------------------------------------

    def driver_time_us(self) -> int:
        """Microseconds since boot; never behind the simulator's own time."""
        elapsed = int((time.monotonic() - self._boot_time) * 1e6)
        return max(elapsed, self.sim.time_us)

    def _running(self) -> bool:
        """Whether the physics runs: once every held driver has been enabled. Then the
        simulator's clock starts at the driver clock's time (no ticks ran while it was still)."""
        if self._held:
            self._held -= {d.name for d in self.drivers if d.state != State.DISABLED}
            if not self._held:
                self.sim.tick = self.driver_time_us() // self.sim.options.period_us
        return not self._held

    def _next_ticks(self, behind_ticks: int = 0) -> int:
        """A chunk as long as every driver allows; when the physics lags by behind_ticks, up to
        that many (CATCH_UP_TICKS at most)."""
        wanted = [w for w in (d.ticks_wanted() for d in self.drivers) if w is not None]
        return min([max(self.sim.options.chunk_ticks, min(behind_ticks, CATCH_UP_TICKS)), *wanted])

    # ---- running -------------------------------------------------------------------------

    def step(self, ticks: int) -> None:
        """Advance synchronously by ticks (in pieces a measurement may ask for)."""
        with self.lock:
            done = 0
            while done < ticks:
                count = min(self._next_ticks(), ticks - done)
                self._advance(count, self.sim.time_us + count * self.sim.options.period_us)
                done += count

    def feed(self, name: str, data: bytes) -> bytes:
        """Synchronous use: host bytes in at the simulator's time, the driver's output out."""
        with self.lock:
            driver = self.driver(name)
            driver.receive(data, self.sim.time_us)
            output = bytes(driver.output)
            driver.output.clear()
            return output

    def _advance(self, ticks: int, now_us: int) -> None:
        for driver in self.drivers:
            driver.before_advance()
        telemetry = self.sim.advance(ticks=ticks)
        for k, driver in enumerate(self.drivers):
            driver.after_advance(telemetry.records(k), now_us)

    def _run(self) -> None:
        period_us = self.sim.options.period_us
        while not self._stop.is_set():
            with self.lock:
                running = self._running()
                chunk_end = self.sim.time_us + self._next_ticks() * period_us
            wait_s = max(0.0, (chunk_end - self.driver_time_us()) * 1e-6) if running else HELD_POLL_S
            self._serve(wait_s)
            with self.lock:
                now = self.driver_time_us()
                if running and now >= chunk_end and not self._stop.is_set():
                    started = time.monotonic()
                    self._advance(self._next_ticks((now - self.sim.time_us) // period_us), now)
                    took = time.monotonic() - started
                    self.stats.chunks += 1
                    self.stats.busy_s += took
                    self.stats.max_advance_s = max(self.stats.max_advance_s, took)
                    self.stats.lag_us = max(0, now - self.sim.time_us)
                    self.stats.max_lag_us = max(self.stats.max_lag_us, self.stats.lag_us)
                self._flush_all()

    def _serve(self, wait_s: float) -> None:
        """Wait up to wait_s for host bytes (or room to write), and handle what came."""
        with self.lock:
            by_fd = {pair.master_fd: self.driver(name) for name, pair in self.ports.items()}
            writers = [fd for fd, driver in by_fd.items() if driver.output]
        readable, writable, _ = select.select([self._wake_r, *by_fd], writers, [], wait_s)
        with self.lock:
            now = self.driver_time_us()
            for fd in readable:
                if fd == self._wake_r:
                    os.read(fd, 64)
                    continue
                data = _read(fd)
                if data:
                    by_fd[fd].receive(data, now)
            self._flush_all()

    def _flush_all(self) -> None:
        for name, pair in self.ports.items():
            driver = self.driver(name)
            if driver.output:
                self.stats.dropped_bytes += flush(pair.master_fd, driver.output)


def _read(fd: int) -> bytes:
    try:
        return os.read(fd, READ_SIZE)
    except BlockingIOError:
        return b""
    except OSError as error:
        if error.errno == errno.EIO:   # no host side open: nothing to read
            return b""
        raise


def flush(fd: int, pending: bytearray) -> int:
    """Write what the pty takes without blocking; keep the rest. When more than
    MAX_PENDING_BYTES wait (nobody reads), the frames after the one in progress are dropped,
    as a driver's full transmit buffer would. Returns the bytes dropped."""
    try:
        written = os.write(fd, pending)
    except BlockingIOError:
        written = 0
    except OSError as error:
        if error.errno != errno.EIO:
            raise
        written = 0
    del pending[:written]
    if len(pending) <= MAX_PENDING_BYTES:
        return 0
    keep = pending.find(b"\x00") + 1   # the frame in progress goes out whole
    dropped = len(pending) - keep
    del pending[keep:]
    return dropped

