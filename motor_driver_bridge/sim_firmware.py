"""The simulated driver's protocol firmware: one per actuator, all on one MachineSimulator.

Host frames arrive as bytes; each command is checked the way the specification says
(device_side.admit_command, the SetpointStream's rules) and acts on the simulator at the present driver
time. After every advance the driver takes its telemetry at the configured interval and sends it
in batches, follows its setpoint buffer, and sends STATUS on every state change, new fault and
stream end. The watchdog, the setpoint gap, over-current and the fault reactions run inside the
simulator's firmware loops; CRC_BURST is counted here, where the frames are decoded.
CONFIGURE's control_flags choose the current loop's decoupling feedforward (protocol 1.1); what
CONFIGURE does not carry (feedforward gains, observer bandwidth) keeps the simulator's
defaults, derived from the nominal model.
"""
from __future__ import annotations

import numpy as np

from motor_driver_bridge.device_side import BurstDetector, Command, DeviceEndpoint, SetpointStream, admit_command
from motor_driver_bridge.protocol import (
    PROTOCOL_MAJOR, PROTOCOL_MINOR, TELEMETRY_DTYPE, ClearFaults, Configure, CurrentCommand, Disable,
    ENCODER_COUNTS, EmergencyStop, Enable, Fault, GetVersion, Halt, Heartbeat, MAX_TELEMETRY, MeasureRL, Result, SetpointBlock,
    SetTelemetry, State, Status, StatusReason, Telemetry, Version)
from motor_driver_bridge.sim_measure import Measurement
from motor_driver_bridge.simulation.firmware import OVER_CURRENT_RATIO   # trip above 1.25 x current_limit_a (spec 9.3)

SETPOINT_CAPACITY = 2048      # samples: two seconds at 1 kHz, room for a 1 s lead and the simulator's lag
FIRMWARE = (0, 1, 0)
BOARD = "sim-foc"
SUPPLY_FAULTS = Fault.UNDER_VOLTAGE | Fault.OVER_VOLTAGE


class SimulatedDriver:
    """Driver `index` of a MachineSimulator, speaking the protocol; output collects the wire
    bytes to send. keep_received records every accepted setpoint sample (for tests)."""

    def __init__(self, sim, index: int, capacity: int = SETPOINT_CAPACITY, keep_received: bool = False):
        self.sim = sim
        self.index = index
        self.name = sim.machine.actuator_names[index]
        self.capacity = capacity
        self.keep_received = keep_received
        self.output = bytearray()
        self.boot()

    def boot(self) -> None:
        """Power-up: DISABLED, NOT_CONFIGURED, telemetry off, no session (the simulator's own
        driver state is reset by MachineSimulator.reset)."""
        self.endpoint = DeviceEndpoint()
        self.configured = False
        self.stream = SetpointStream(self.capacity, self.sim.settings[self.index].setpoint_interval_us)
        self.telemetry_interval_us = 0
        self.telemetry_batch = 1
        self.samples_taken = 0
        self._pending = np.zeros(0, TELEMETRY_DTYPE)
        self._burst = BurstDetector()
        self.measurement: Measurement | None = None
        self.received: list[tuple[int, np.ndarray]] = []
        self.supply_v = float(self.sim.machine.true_motors.supply_voltage_v[self.index])
        self.heard_us = -1                       # driver time of the host's latest valid frame
        self._reported = (self.state, self.faults)

    # ---- what the host sees --------------------------------------------------------------

    @property
    def state(self) -> State:
        return self.sim.state_of(self.index)

    @property
    def faults(self) -> int:
        latched = int(self.sim.faults_of(self.index))
        return latched if self.configured else latched | Fault.NOT_CONFIGURED

    def version(self) -> Version:
        return Version(PROTOCOL_MAJOR, PROTOCOL_MINOR, *FIRMWARE, self.capacity, 1024, ENCODER_COUNTS,
                       self.sim.options.current_loop_hz, 0x51000 + self.index, BOARD)

    # ---- host frames ---------------------------------------------------------------------

    def receive(self, data: bytes, now_us: int) -> None:
        """Handle the host's bytes: one ACK per frame that passed the CRC, then its replies."""
        for command in self.endpoint.feed(data):
            self.heard_us = now_us               # any valid host frame feeds the watchdog
            result, detail = self._execute(command, now_us)
            self.output += self.endpoint.ack(
                command, result, state=self.state, faults=self.faults, driver_time_us=now_us,
                next_sample=self.stream.next_sample, buffer_fill=self.stream.fill, detail=detail)
            if result == Result.OK and isinstance(command.message, GetVersion):
                self.output += self.endpoint.send(self.version(), ack=command.seq)
            self._report(now_us)
        self._check_burst(now_us)

    def _execute(self, command: Command, now_us: int) -> tuple[Result, int]:
        result, detail = admit_command(command, self.state, self.faults)
        if result != Result.OK:
            return result, detail
        return self._HANDLERS[type(command.message)](self, command.message, command.seq, now_us)

    def _configure(self, config: Configure, seq: int, now_us: int) -> tuple[Result, int]:
        if config.setpoint_interval_us < self.sim.options.min_setpoint_interval_us:
            return Result.BAD_VALUE, Configure.offset_of("setpoint_interval_us")
        limit = config.current_limit_a
        self.sim.configure(
            self.index, resistance_ohm=config.resistance_ohm, inductance_h=config.inductance_h,
            current_bandwidth_hz=config.current_bandwidth_hz, current_kp=config.current_kp,
            current_ki=config.current_ki, position_kp=config.position_kp, position_ki=config.position_ki,
            position_kd=config.position_kd, velocity_kp=config.velocity_kp, velocity_ki=config.velocity_ki,
            current_limit_a=limit, over_current_a=OVER_CURRENT_RATIO * limit,
            supply_nominal_v=config.supply_nominal_v, supply_min_v=config.supply_min_v,
            supply_max_v=config.supply_max_v, halt_decel_rad_s2=config.halt_decel_rad_s2,
            setpoint_interval_us=config.setpoint_interval_us, watchdog_timeout_ms=config.watchdog_timeout_ms,
            hold_time_ms=config.hold_time_ms, hold_on_fault=config.hold_on_fault,
            brake=config.has_brake, fault_line=config.on_fault_line, loop_mode=config.loop_mode,
            decoupling=config.decoupling)
        self.configured = True
        self.stream = SetpointStream(self.capacity, config.setpoint_interval_us)
        self._set_telemetry(config.telemetry_interval_us, config.telemetry_batch)
        return Result.OK, 0

    def _enable(self, message: Enable, seq: int, now_us: int) -> tuple[Result, int]:
        if self.state == State.DISABLED:
            self.sim.enable(self.index)
        return Result.OK, 0

    def _disable(self, message: Disable, seq: int, now_us: int) -> tuple[Result, int]:
        self._end_measurement(abort=True)
        self.sim.disable(self.index)
        self.stream.reset()
        return Result.OK, 0

    def _halt(self, message: Halt, seq: int, now_us: int) -> tuple[Result, int]:
        state = self.state
        if state == State.MEASURING:
            self._end_measurement(abort=True)
            self.sim.disable(self.index)
        elif state in (State.STREAMING, State.CURRENT, State.STOPPING) or self.stream.active:
            self.sim.halt(self.index)
        self.stream.reset()
        return Result.OK, 0

    def _emergency_stop(self, message: EmergencyStop, seq: int, now_us: int) -> tuple[Result, int]:
        """Protocol 1.2 ESTOP: the latched EMERGENCY_STOP makes the firmware hold where the rotor
        is from the next tick (no ramp) and drops the stream; a measurement is aborted."""
        self._end_measurement(abort=True)
        self.stream.reset()
        self.sim.inject_faults(self.index, Fault.EMERGENCY_STOP)
        return Result.OK, 0

    def _setpoints(self, block: SetpointBlock, seq: int, now_us: int) -> tuple[Result, int]:
        before = self.stream.next_sample
        result = self.stream.offer(block, now_us)
        if result != Result.OK:
            return result, 0
        self.sim.push_setpoints(self.index, block.start_index, block.positions, block.velocities,
                                block.accelerations, start_time_us=block.start_time_us,
                                end_of_stream=block.end_of_stream, replace=block.replace)
        if self.keep_received:
            skip = 0 if block.replace else before - block.start_index
            self.received.append((block.start_index if block.replace else before, block.positions[skip:].copy()))
        return Result.OK, 0

    def _current(self, command: CurrentCommand, seq: int, now_us: int) -> tuple[Result, int]:
        limit = self.sim.settings[self.index].current_limit_a
        for name in ("iq_a", "id_a"):
            if abs(getattr(command, name)) > limit:
                return Result.BAD_VALUE, CurrentCommand.offset_of(name)
        self.stream.reset()
        self.sim.command_current(self.index, command.iq_a, command.duration_us * 1e-6, command.id_a)
        return Result.OK, 0

    def _telemetry(self, command: SetTelemetry, seq: int, now_us: int) -> tuple[Result, int]:
        self._set_telemetry(command.interval_us, command.batch)
        return Result.OK, 0

    def _measure(self, request: MeasureRL, seq: int, now_us: int) -> tuple[Result, int]:
        limit = self.sim.settings[self.index].current_limit_a
        self.measurement = Measurement(request, seq, limit, self.sim.period_s)
        self._apply_step()     # MEASURING from now on, as the ACK reports
        return Result.OK, 0

    def _clear_faults(self, message: ClearFaults, seq: int, now_us: int) -> tuple[Result, int]:
        settings = self.sim.settings[self.index]
        persisting = 0
        if self.supply_v < settings.supply_min_v:
            persisting |= Fault.UNDER_VOLTAGE
        if self.supply_v > settings.supply_max_v:
            persisting |= Fault.OVER_VOLTAGE
        self.sim.clear_faults(self.index)
        if persisting:
            self.sim.inject_faults(self.index, persisting)
            return Result.FAULT_ACTIVE, 0
        return Result.OK, 0

    def _nothing(self, message, seq: int, now_us: int) -> tuple[Result, int]:
        return Result.OK, 0

    _HANDLERS = {GetVersion: _nothing, Heartbeat: _nothing, Configure: _configure, Enable: _enable,
                 Disable: _disable, Halt: _halt, SetpointBlock: _setpoints, CurrentCommand: _current,
                 SetTelemetry: _telemetry, MeasureRL: _measure, ClearFaults: _clear_faults,
                 EmergencyStop: _emergency_stop}

    def _set_telemetry(self, interval_us: int, batch: int) -> None:
        """Rounded down to a whole number of control periods, at least one (0: off)."""
        period = self.sim.options.period_us
        self.telemetry_interval_us = 0 if interval_us == 0 else max(period, interval_us // period * period)
        self.telemetry_batch = min(max(1, batch), MAX_TELEMETRY)

    # ---- the simulator's ticks -----------------------------------------------------------

    def ticks_wanted(self) -> int | None:
        """How many ticks may run before this driver must act again (None: any)."""
        return None if self.measurement is None else self.measurement.step.ticks

    def before_advance(self) -> None:
        """Feed the watchdog if the host was heard at or after the time this chunk starts: when
        the simulator runs behind the clock, frames spread over the lag arrive together, and the
        chunks that catch up must still count as heard until the time of the latest."""
        if self.heard_us >= self.sim.time_us:
            self.sim.heartbeat(self.index)
        if self.measurement is not None:
            self._apply_step()

    def after_advance(self, rows: np.ndarray, now_us: int) -> None:
        """rows: this driver's telemetry records of the ticks just run."""
        if len(rows):
            self.supply_v = float(rows["vcc_rails"][-1])
        self._follow_measurement(rows)
        executed = self.stream.pop_due(self.sim.time_us - self.sim.options.period_us)   # up to the last tick
        ended = bool(executed) and executed[-1].final
        if self.stream.active and (self.state not in (State.IDLE, State.STREAMING) or self.faults):
            self.stream.reset()    # a fault or the firmware's own stop dropped the stream
        self._take_telemetry(rows)
        self._check_burst(now_us)
        self._report(now_us, StatusReason.STREAM_END if ended else None)

    def _apply_step(self) -> None:
        step = self.measurement.step
        self.sim.disable(self.index)      # the simulator takes a new voltage from DISABLED only
        self.sim.command_voltage(self.index, step.voltage_v, 0.0, step.ticks * self.sim.period_s)

    def _follow_measurement(self, rows: np.ndarray) -> None:
        if self.measurement is None:
            return
        if self.state != State.MEASURING or self.faults & ~Fault.NOT_CONFIGURED:
            self._end_measurement(abort=True)
            return
        self.measurement.take(rows)
        if self.measurement.step is None:
            self._end_measurement(abort=False)

    def _end_measurement(self, abort: bool) -> None:
        """Bridges off, MEASURE_RESULT (header ack = the request's seq)."""
        measurement = self.measurement
        if measurement is None:
            return
        self.measurement = None
        result = measurement.abort() if abort else measurement.result
        self.sim.disable(self.index)
        self.output += self.endpoint.send(result, ack=measurement.seq)

    def _take_telemetry(self, rows: np.ndarray) -> None:
        if not self.telemetry_interval_us or not len(rows):
            return
        period = self.sim.options.period_us
        every = self.telemetry_interval_us // period
        taken = rows[(rows["timestamp_us"] // period) % every == 0]
        self._pending = np.concatenate([self._pending, taken])
        batch = self.telemetry_batch
        while len(self._pending) >= batch:
            self.output += self.endpoint.send(Telemetry(self.samples_taken & 0xFFFFFFFF, self._pending[:batch]))
            self.samples_taken += batch
            self._pending = self._pending[batch:]

    def _check_burst(self, now_us: int) -> None:
        if self._burst.update(self.endpoint.rejected, now_us) and not self.faults & Fault.CRC_BURST:
            self.sim.inject_faults(self.index, Fault.CRC_BURST)

    def _report(self, now_us: int, reason: StatusReason | None = None) -> None:
        """STATUS on a state change, a newly latched fault, a stream's end."""
        state, faults = self.state, self.faults
        old_state, old_faults = self._reported
        self._reported = (state, faults)
        if faults & ~old_faults & ~Fault.NOT_CONFIGURED:
            reason = StatusReason.FAULT
        elif reason is None and state != old_state:
            reason = StatusReason.STATE_CHANGE
        if reason is None:
            return
        self.output += self.endpoint.send(Status(
            now_us, state, reason, faults, self.stream.next_sample, self.stream.fill,
            self.endpoint.rejected & 0xFFFF, self.supply_v))
