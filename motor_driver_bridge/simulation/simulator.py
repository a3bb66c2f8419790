"""MachineSimulator: the whole machine (true physics) and one simulated driver per actuator.

    sim = MachineSimulator(load_machine("corexy_printer"))
    sim.enable("a"); sim.enable("b")
    sim.push_setpoints("a", 0, positions, velocities, accelerations, end_of_stream=True)
    telemetry = sim.advance(0.5)          # Telemetry: (n_samples, n_drivers) per field

Commands act at the present simulated time, between chunks; advance runs the jitted loops
(loop.run_chunk) chunk by chunk. The host streams per driver, as over the serial protocol; the
simulator keeps each driver's received samples and hands every chunk the window it can reach.
Everything runs in float64 inside jax.enable_x64 (unwrapped angles reach thousands of rad, where
float32 cannot hold the 1e-5 rad a current tick moves); the global x64 flag is left alone.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from machine_models.config import MachineConfig
from machine_models.inverse_model import plant_from_machine
from motor_driver_bridge.device_side import ALLOWED_STATES
from motor_driver_bridge.protocol import TELEMETRY_DTYPE, Fault, MsgType, State
from motor_driver_bridge.simulation import encoder as enc
from motor_driver_bridge.simulation import firmware as fw
from motor_driver_bridge.simulation import loop, packing
from motor_driver_bridge.simulation import plant as pl
from motor_driver_bridge.simulation.phasor import SMALL_ANGLE_RAD
from motor_driver_bridge.simulation.spline import Reference


@dataclass(frozen=True)
class SimulationOptions:
    current_loop_hz: int = 10_000
    position_loop_hz: int = 1_000           # also the observer and telemetry rate
    chunk_ticks: int = 10                   # position ticks per jitted call
    min_setpoint_interval_us: int = 1000    # sizes the setpoint window of a chunk
    position_bandwidth_hz: float = 40.0     # default position PID design
    current_bandwidth_hz: float = 1000.0    # default current PI design
    setpoint_interval_us: int = 1000
    current_noise_a: float = 0.005          # current-sense noise, one sigma per dq axis
    encoder_bits: int = 14
    encoder_error_orders: tuple[int, ...] = (1, 2)          # harmonics of the mechanical angle
    encoder_error_deg: tuple[float, ...] = (0.1, 0.03)      # their amplitudes
    detent_torque_nm: float = 0.0           # cogging amplitude, every motor
    bridge_limit_ratio: float = 1.3         # H-bridge current limit over the true current limit
    noise_block_ticks: int = 1000           # position ticks of sensor noise drawn at once
    energy_ledger: bool = False             # account energy every current tick (truth() energies)

    @property
    def sub_ticks(self) -> int:
        return self.current_loop_hz // self.position_loop_hz

    @property
    def period_us(self) -> int:
        return 1_000_000 // self.position_loop_hz

    def problem(self) -> str | None:
        if self.position_loop_hz <= 0 or 1_000_000 % self.position_loop_hz:
            return "position_loop_hz must divide 1 MHz (integer microsecond ticks)"
        if self.current_loop_hz <= 0 or self.current_loop_hz % self.position_loop_hz:
            return "current_loop_hz must be a multiple of position_loop_hz"
        if self.chunk_ticks < 1 or self.min_setpoint_interval_us < 1 or self.noise_block_ticks < 1:
            return "chunk_ticks, min_setpoint_interval_us and noise_block_ticks must be positive"
        if len(self.encoder_error_orders) != len(self.encoder_error_deg):
            return "encoder_error_orders and encoder_error_deg differ in length"
        return None


class Telemetry(NamedTuple("TelemetryFields", [(name, np.ndarray) for name in TELEMETRY_DTYPE.names])):
    """Seed table 5.2 per driver, the fields of protocol.TELEMETRY_DTYPE: every field
    (n_samples, n_drivers), one sample per position tick."""
    __slots__ = ()

    def records(self, driver: int) -> np.ndarray:
        """One driver's samples as protocol.TELEMETRY_DTYPE records (a TELEMETRY frame's body)."""
        out = np.empty(len(self.timestamp_us), TELEMETRY_DTYPE)
        for name, column in zip(TELEMETRY_DTYPE.names, self):
            out[name] = column[:, driver]
        return out


assert Telemetry._fields == ("timestamp_us", *loop.TELEMETRY_FIELDS)   # MachineSimulator._telemetry relies on it


class Truth(NamedTuple):
    """The true machine at the telemetry instants: per motor (n_samples, n_drivers), per axis
    (n_samples, n_axes). current_q_mean: the q current averaged over the position tick that
    starts at the sample, the one that made the torque (the sampled current_q differs from it at
    speed: the PWM holds its voltage in the stator while the rotor turns)."""
    actuator_angle: np.ndarray
    actuator_speed: np.ndarray
    current_d: np.ndarray
    current_q: np.ndarray
    current_q_mean: np.ndarray
    axis_position: np.ndarray
    axis_velocity: np.ndarray


class _Stream:
    """The setpoint samples one driver has received and not yet passed: rows of (position,
    velocity, acceleration)."""

    def __init__(self, epoch_us: int, interval_us: int, first_index: int):
        self.epoch_us = epoch_us          # when sample 0 is due
        self.interval_us = interval_us
        self.first = first_index          # stream index of samples[0]
        self.samples = np.zeros((0, 3))
        self.ended = False

    @property
    def next_index(self) -> int:
        return self.first + len(self.samples)

    def append(self, start_index: int, positions, velocities, accelerations, end: bool) -> None:
        skip = self.next_index - start_index
        rows = np.stack([positions[skip:], velocities[skip:], accelerations[skip:]], axis=1)
        self.samples = np.concatenate([self.samples, rows])
        self.ended = end

    def truncate(self, start_index: int) -> None:
        """Forget the samples from start_index on (a replacement follows)."""
        keep = max(start_index - self.first, 0)
        self.samples = self.samples[:keep]
        self.ended = False

    def final_time_us(self) -> int:
        return self.epoch_us + (self.next_index - 1) * self.interval_us

    def fill(self, now_us: int, window: np.ndarray):
        """Write the samples from the one the interval of now_us starts with (never past the
        last sample) into window (rows, 3); returns (valid, final, first_t)."""
        elapsed = (now_us - self.epoch_us) / self.interval_us
        held = len(self.samples)
        start = min(max(math.floor(elapsed), self.first), self.first + held - 1)
        if start > self.first:
            self.samples = self.samples[start - self.first:]
            held -= start - self.first
            self.first = start
        valid = min(len(window), held)
        window[:valid] = self.samples[:valid]
        return valid, self.ended and valid == held, elapsed - start


_FOLLOWING = frozenset({int(State.IDLE), int(State.STREAMING)})   # states that keep a stream


def _x64(method):
    @functools.wraps(method)
    def wrapped(*args, **kwargs):
        with jax.enable_x64(True):
            return method(*args, **kwargs)
    return wrapped


class MachineSimulator:
    """The machine's true physics with one simulated closed-loop driver per actuator."""

    @_x64
    def __init__(self, machine: MachineConfig, options: SimulationOptions | None = None, seed: int = 0):
        self.machine = machine
        self.options = options or SimulationOptions()
        problem = self.options.problem()
        if problem:
            raise ValueError(f"SimulationOptions: {problem}")
        self.n_drivers = machine.n_actuators
        self._truth = plant_from_machine(machine, truth=True)
        dt = 1.0 / self.options.current_loop_hz
        rate = pl.friction_stiffness_rate(self._truth)
        if rate * dt > 1.0:
            raise ValueError(f"{machine.name}: friction stiffness {rate:.0f}/s needs current_loop_hz >= {rate:.0f}"
                             " for the explicit mechanics step")
        nominal = plant_from_machine(machine)
        self.settings = fw.default_settings(nominal, self.options.position_bandwidth_hz,
                                            self.options.current_bandwidth_hz, self.options.setpoint_interval_us)
        self._statics = loop.Statics(self.options.chunk_ticks, self.options.sub_ticks,
                                     self.options.detent_torque_nm != 0.0, self.options.energy_ledger)
        self._window = math.ceil(self.options.chunk_ticks * self.options.period_us
                                 / self.options.min_setpoint_interval_us) + 2
        self.reset(seed)
        self._chunk = loop.compiled_chunk(self._statics, self._layouts)

    # ---- set-up ----------------------------------------------------------------------------

    @_x64
    def reset(self, seed: int = 0) -> None:
        """Every driver DISABLED (settings kept), the machine at rest at its start position,
        time 0. seed fixes the encoder error phases and all sensor noise."""
        options = self.options
        phase_key, self._noise_key = jax.random.split(jax.random.PRNGKey(seed))
        n_harmonics = len(options.encoder_error_orders)
        phases = jax.random.uniform(phase_key, (self.n_drivers, n_harmonics), maxval=2 * np.pi, dtype=jnp.float64)
        amplitudes = np.tile(np.radians(options.encoder_error_deg), (self.n_drivers, 1))
        encoder = enc.encoder_model(options.encoder_bits, options.encoder_error_orders, amplitudes, phases)
        self._check_commutation(encoder)
        motors = self._truth.motors
        plant_c = pl.plant_constants(self._truth, 1.0 / options.current_loop_hz,
                                     options.bridge_limit_ratio * np.asarray(motors.current_limit_a),
                                     np.full(self.n_drivers, options.detent_torque_nm))
        constants = loop.LoopConstants(plant_c, encoder, jnp.asarray(motors.supply_voltage_v),
                                       jnp.asarray(self.period_s), jnp.eye(self.n_drivers))
        self._constants = constants
        position = jnp.asarray(self.machine.start_position_m, dtype=jnp.float64)
        zeros, still = jnp.zeros(self.n_drivers), jnp.zeros_like(position)
        theta = pl.actuator_angles(plant_c, position)
        plant = pl.PlantState(position, still, theta, zeros, zeros, zeros)
        energy = pl.EnergyLedger(zeros, zeros, zeros, still)
        state = loop.SimState(plant, energy, fw.initial_state(theta))
        config = fw.firmware_config(self.settings, self.period_s)
        n = self.n_drivers
        inputs = loop.ChunkInputs(self._empty_window(), np.zeros(n), np.zeros(()), np.zeros(()))
        self._layouts = loop.Layouts(packing.layout_of(state), packing.layout_of(constants),
                                     packing.layout_of(config), packing.layout_of(inputs))
        self._inputs_vector = packing.pack(inputs)
        self._mode_slice = _leaf_slice(self._layouts.state, state, state.firmware.mode)
        self._inputs = packing.views(self._layouts.inputs, self._inputs_vector)
        self._state_vector = jnp.asarray(packing.pack(state))
        self._constants_vector = jnp.asarray(packing.pack(constants))
        self._config_vector = jnp.asarray(packing.pack(config))
        self._host = None
        self._noise_block, self._noise_index = None, -1
        self.tick = 0
        self._streams: list[_Stream | None] = [None] * self.n_drivers
        self._contact = np.zeros(self.n_drivers, dtype=bool)

    def _check_commutation(self, encoder) -> None:
        worst = float(np.max(np.asarray(self._truth.motors.pole_pairs))) * enc.largest_error_rad(encoder)
        if worst > SMALL_ANGLE_RAD:
            raise ValueError(f"encoder error reaches {worst:.2f} rad electrical, beyond {SMALL_ANGLE_RAD} rad:"
                             " a driver this badly calibrated would not commutate")

    def driver_index(self, driver: int | str) -> int:
        if isinstance(driver, str):
            if driver not in self.machine.actuator_names:
                raise ValueError(f"no driver {driver!r} (drivers: {', '.join(self.machine.actuator_names)})")
            return self.machine.actuator_names.index(driver)
        if not 0 <= driver < self.n_drivers:
            raise ValueError(f"driver index {driver} outside 0..{self.n_drivers - 1}")
        return int(driver)

    # ---- reading ---------------------------------------------------------------------------

    @property
    def time_us(self) -> int:
        return self.tick * self.options.period_us

    @property
    def period_s(self) -> float:
        return self.options.period_us * 1e-6

    def _host_state(self) -> loop.SimState:
        """The state as numpy arrays (fetched once per change)."""
        if self._host is None:
            self._host = packing.unpack(self._layouts.state, np.asarray(self._state_vector))
        return self._host

    def _modes(self) -> np.ndarray:
        """Every driver's State, read without unpacking the rest of the state."""
        if self._host is not None:
            return self._host.firmware.mode
        return np.asarray(self._state_vector)[self._mode_slice]

    def state_of(self, driver: int | str) -> State:
        return State(int(self._modes()[self.driver_index(driver)]))

    def faults_of(self, driver: int | str) -> Fault:
        return Fault(int(self._host_state().firmware.faults[self.driver_index(driver)]))

    @property
    def encoder(self) -> enc.EncoderModel:
        """The encoders' model (its error phases are drawn at reset): encoder.calibration_error."""
        return self._constants.encoder

    def truth(self) -> dict[str, np.ndarray]:
        """The true machine now: axis and actuator states, true dq currents; with the option
        energy_ledger, energies since reset (J): supplied to and lost in each winding, friction,
        and the kinetic, potential and magnetic energy held now."""
        plant, energy = self._host_state().plant, self._host_state().energy
        state = {"axis_position": plant.position, "axis_velocity": plant.velocity, "actuator_angle": plant.angle,
                 "actuator_speed": plant.speed, "current_d": plant.current_d, "current_q": plant.current_q}
        if not self.options.energy_ledger:
            return state
        with jax.enable_x64(True):
            constants = self._constants.plant
            return {**state, "energy_supplied": energy.supplied, "energy_copper": energy.copper,
                    "energy_friction": float(np.sum(energy.rotor_friction) + np.sum(energy.axis_friction)),
                    "energy_kinetic": float(pl.kinetic_energy(constants, plant.velocity)),
                    "energy_potential": float(pl.potential_energy(constants, plant.position)),
                    "energy_magnetic": float(pl.magnetic_energy(constants, plant.current_d, plant.current_q))}

    # ---- commands --------------------------------------------------------------------------

    @_x64
    def configure(self, driver: int | str, **changes) -> None:
        """Change one driver's DriverSettings (names as its fields); ValueError if invalid."""
        index = self.driver_index(driver)
        updated = fw.changed(self.settings[index], **changes)
        if updated.setpoint_interval_us < self.options.min_setpoint_interval_us:
            raise ValueError(f"setpoint_interval_us {updated.setpoint_interval_us} below the simulator's"
                             f" min_setpoint_interval_us {self.options.min_setpoint_interval_us}")
        if self._streams[index] is not None and updated.setpoint_interval_us != self.settings[index].setpoint_interval_us:
            raise ValueError("setpoint_interval_us cannot change while a stream is active")
        self.settings[index] = updated
        self._config_vector = jnp.asarray(packing.pack(fw.firmware_config(self.settings, self.period_s)))
        self._contact[index] = True

    def enable(self, driver: int | str) -> None:
        """DISABLED -> IDLE: bridges on, holding the present (observed) position."""
        index = self._admit(driver, MsgType.ENABLE)
        observed = float(self._host_state().firmware.observer.position[index])
        self._edit(index, mode=State.IDLE, hold_position=observed, reference=(observed, 0.0, 0.0, 0.0),
                   loop_integral=0.0, integral_d=0.0, integral_q=0.0)

    def disable(self, driver: int | str) -> None:
        """Any state -> DISABLED: phases off, stream dropped, commands cancelled (faults stay)."""
        index = self.driver_index(driver)
        self._streams[index] = None
        self._edit(index, mode=State.DISABLED, command_ticks=0)

    def halt(self, driver: int | str) -> None:
        """Drop the stream and decelerate at halt_decel_rad_s2 to rest, then IDLE."""
        index = self.driver_index(driver)
        self._streams[index] = None
        mode = self.state_of(index)
        if mode in (State.DISABLED, State.HOLDING):
            self._contact[index] = True
            return
        if mode not in (State.STREAMING, State.STOPPING):
            observer = self._host_state().firmware.observer
            self._edit(index, reference=(float(observer.position[index]), float(observer.velocity[index]), 0.0, 0.0))
        self._edit(index, mode=State.STOPPING, command_ticks=0)

    def clear_faults(self, driver: int | str) -> None:
        """Clear the latched faults; a cause that persists raises its fault again next tick.
        HOLDING goes IDLE on the position it held (protocol 1.2: a gravity-loaded axis is put
        back in service without letting go)."""
        index = self.driver_index(driver)
        if self.state_of(index) == State.HOLDING:
            self._edit(index, faults=0, mode=State.IDLE)
        else:
            self._edit(index, faults=0)

    def inject_faults(self, driver: int | str, faults: Fault) -> None:
        """Latch fault bits as if the firmware had detected them; it reacts on the next tick
        (hold then disable, or disable at once, by protocol.HOLD_THEN_DISABLE / DISABLE_AT_ONCE)."""
        index = self.driver_index(driver)
        self._edit(index, faults=int(self.faults_of(index)) | int(faults))

    def heartbeat(self, driver: int | str) -> None:
        """Host contact without a command: feeds the watchdog."""
        self._contact[self.driver_index(driver)] = True

    def command_current(self, driver: int | str, iq: float, duration_s: float, id: float = 0.0) -> None:
        """Direct current targets (A) for duration_s, then 0 A (state stays CURRENT)."""
        index = self._admit(driver, MsgType.CURRENT)
        self._streams[index] = None
        self._edit(index, mode=State.CURRENT, command_q=float(iq), command_d=float(id),
                   command_ticks=self._ticks(duration_s))

    def command_voltage(self, driver: int | str, vd: float, vq: float, duration_s: float) -> None:
        """Open-loop dq voltages (V, in the driver's frame) for duration_s with the current loop
        off (MEASURING), then the phases off (DISABLED). With vq = 0 the rotor feels no torque:
        the R/L measurement."""
        index = self._admit(driver, MsgType.MEASURE_RL)
        self._streams[index] = None
        self._edit(index, mode=State.MEASURING, command_d=float(vd), command_q=float(vq),
                   command_ticks=self._ticks(duration_s), integral_d=0.0, integral_q=0.0)

    def push_setpoints(self, driver: int | str, start_index: int, positions, velocities, accelerations,
                       start_time_us: int | None = None, end_of_stream: bool = False,
                       replace: bool = False) -> int:
        """Append stream samples (rad, rad/s, rad/s^2) from start_index; returns the next index.

        The first block of a stream fixes its clock: sample start_index is due at start_time_us
        (default: one setpoint interval from now). Samples already held are skipped; a block
        starting after the next index, or after the end, is refused (ValueError). replace: the
        held samples from start_index on are dropped first (protocol 1.2); start_index must lie
        after the sample now executing."""
        index = self._admit(driver, MsgType.SETPOINTS)
        columns = [np.asarray(c, dtype=np.float64).ravel() for c in (positions, velocities, accelerations)]
        if not len(columns[0]) == len(columns[1]) == len(columns[2]) or not len(columns[0]):
            raise ValueError("positions, velocities and accelerations must be non-empty and of one length")
        if not all(np.isfinite(c).all() for c in columns):
            raise ValueError("setpoints must be finite")
        interval = self.settings[index].setpoint_interval_us
        stream = self._streams[index]
        if stream is None:
            due = self.time_us + interval if start_time_us is None else int(start_time_us)
            if due <= self.time_us:
                raise ValueError(f"stream start {due} us is not after now ({self.time_us} us)")
            stream = _Stream(due - start_index * interval, interval, start_index)
            self._streams[index] = stream
        elif start_index > stream.next_index:
            raise ValueError(f"setpoint gap: block starts at {start_index}, next expected {stream.next_index}")
        elif replace:
            due_us = stream.epoch_us + start_index * interval
            if due_us <= self.time_us or start_index <= stream.first:
                raise ValueError(f"replacement from sample {start_index} (due {due_us} us) is not after the"
                                 f" sample executing now ({self.time_us} us)")
            stream.truncate(start_index)
        elif stream.ended:
            raise ValueError("the stream has ended")
        if start_index + len(columns[0]) > stream.next_index:
            stream.append(start_index, *columns, end_of_stream)
        self._contact[index] = True
        return stream.next_index

    def _admit(self, driver: int | str, msg_type: MsgType) -> int:
        """The driver index, if its state and faults allow the command (as device_side.admit)."""
        index = self.driver_index(driver)
        firmware = self._host_state().firmware
        if firmware.faults[index]:
            raise ValueError(f"driver {self.machine.actuator_names[index]}: faults latched ({self.faults_of(index)!r})")
        if int(firmware.mode[index]) not in ALLOWED_STATES[msg_type]:   # plain ints: enum calls cost 0.1 ms
            raise ValueError(f"driver {self.machine.actuator_names[index]}: {msg_type.name} not allowed in"
                             f" {self.state_of(index).name}")
        return index

    def _ticks(self, duration_s: float) -> int:
        if not duration_s > 0:
            raise ValueError(f"duration must be positive, got {duration_s}")
        return max(1, round(duration_s / self.period_s))

    def _edit(self, index: int, **values) -> None:
        """Set fields of one driver's firmware state (reference takes a 4-tuple)."""
        state = self._host_state()
        firmware = state.firmware
        changes = {}
        for name, value in values.items():
            if name == "reference":
                changes[name] = Reference(*(_with(field, index, v) for field, v in zip(firmware.reference, value)))
            else:
                changes[name] = _with(getattr(firmware, name), index, value)
        self._host = state._replace(firmware=firmware._replace(**changes))
        with jax.enable_x64(True):
            self._state_vector = jnp.asarray(packing.pack(self._host))
        self._contact[index] = True

    # ---- running ---------------------------------------------------------------------------

    def advance(self, seconds: float | None = None, ticks: int | None = None) -> Telemetry:
        """Run for seconds (rounded to ticks) or ticks; the telemetry of every tick."""
        return self._telemetry(self._run(self._tick_count(seconds, ticks)))

    def advance_with_truth(self, seconds: float | None = None, ticks: int | None = None) -> tuple[Telemetry, Truth]:
        table = self._run(self._tick_count(seconds, ticks))
        return self._telemetry(table), self._truth_series(table)

    @_x64
    def _run(self, total: int) -> np.ndarray:
        """Run total ticks; their rows (loop.run_chunk)."""
        block_ticks = self.options.noise_block_ticks
        rows = []
        done = 0
        while done < total:
            offset = self._noise_for(self.tick)
            count = min(self.options.chunk_ticks, total - done, block_ticks - offset)
            self._fill_window()
            inputs = self._inputs
            inputs.contact[:] = self._contact
            inputs.first_tick[...] = offset
            inputs.n_ticks[...] = count
            self._contact[:] = False
            self._state_vector, table = self._chunk(self._state_vector, self._constants_vector, self._config_vector,
                                                    self._inputs_vector, self._noise_block)
            self._host = None
            rows.append(np.asarray(table)[:count])
            self.tick += count
            done += count
            self._retire_streams()
        return np.concatenate(rows) if rows else np.zeros((0, self._row_width()))

    def _noise_for(self, tick: int) -> int:
        """Load the noise block holding tick; the tick's row in it. Block b is drawn with
        fold_in(key, b): the noise of a tick does not depend on how advance was called."""
        block, offset = divmod(tick, self.options.noise_block_ticks)
        if block != self._noise_index:
            # chunk_ticks rows more than the block holds: a chunk's fixed-size slice never runs
            # off the end (its last ticks there are never run: chunks stop at the block's end)
            rows = self.options.noise_block_ticks + self.options.chunk_ticks
            draw = _noise_function(rows, self.options.sub_ticks, self.n_drivers)
            self._noise_block = draw(jax.random.fold_in(self._noise_key, block), std_a=self.options.current_noise_a)
            self._noise_index = block
        return offset

    def _row_width(self) -> int:
        return len(loop.TELEMETRY_FIELDS) * self.n_drivers + len(loop.TRUTH_FIELDS) * self.n_drivers \
            + 2 * self.machine.n_axes

    def _tick_count(self, seconds, ticks) -> int:
        if (seconds is None) == (ticks is None):
            raise ValueError("give seconds or ticks")
        count = int(ticks) if ticks is not None else round(seconds / self.period_s)
        if count < 0:
            raise ValueError(f"cannot advance by {count} ticks")
        return count

    def _empty_window(self) -> fw.StreamWindow:
        n = self.n_drivers
        return fw.StreamWindow(np.zeros((self._window, n, 3)), *(np.zeros(n) for _ in range(5)), np.ones(n))

    def _fill_window(self) -> None:
        """Each driver's samples reachable from now, written into the packed inputs vector."""
        window = self._inputs.window
        window.present[:] = 0.0
        now, period = self.time_us, self.options.period_us
        for k, stream in enumerate(self._streams):
            if stream is None:
                continue
            window.valid[k], window.final[k], window.first_t[k] = stream.fill(now, window.samples[:, k])
            window.present[k] = 1.0
            window.step[k] = period / stream.interval_us
            window.interval[k] = stream.interval_us * 1e-6

    def _retire_streams(self) -> None:
        """Forget streams the firmware has dropped, or finished: its final sample due by the
        last tick run, and the driver out of STREAMING (a final sample between two ticks is
        the next tick's to execute, whenever the chunk ends)."""
        if not any(self._streams):
            return
        modes = self._modes().astype(int).tolist()
        last_tick_us = self.time_us - self.options.period_us
        for k, stream in enumerate(self._streams):
            if stream is None:
                continue
            finished = stream.ended and last_tick_us >= stream.final_time_us() and modes[k] != State.STREAMING
            if finished or modes[k] not in _FOLLOWING:
                self._streams[k] = None

    def _telemetry(self, table: np.ndarray) -> Telemetry:
        n, total = self.n_drivers, len(table)
        # (field, sample, driver) views of the table, fields in Telemetry's order after the stamps
        columns = table[:, :len(loop.TELEMETRY_FIELDS) * n].reshape(total, len(loop.TELEMETRY_FIELDS), n)
        columns = columns.transpose(1, 0, 2)
        stamps = np.arange(self.tick - total, self.tick, dtype=np.uint64) * np.uint64(self.options.period_us)
        return Telemetry(np.repeat(stamps[:, None], n, axis=1), columns[0].astype(np.uint16), *columns[1:])

    def _truth_series(self, table: np.ndarray) -> Truth:
        n, n_axes = self.n_drivers, self.machine.n_axes
        rows = table[:, len(loop.TELEMETRY_FIELDS) * n:]
        motor = [rows[:, k * n:(k + 1) * n] for k in range(len(loop.TRUTH_FIELDS))]
        axes = len(loop.TRUTH_FIELDS) * n
        return Truth(*motor, rows[:, axes:axes + n_axes], rows[:, axes + n_axes:])


def _leaf_slice(layout: packing.Layout, tree, leaf) -> slice:
    """Where leaf (an array of tree, by identity) lies in tree's packed vector."""
    k = next(i for i, x in enumerate(jax.tree.leaves(tree)) if x is leaf)
    return slice(layout.offsets[k], layout.offsets[k + 1])


def _with(array: np.ndarray, index: int, value) -> np.ndarray:
    changed = np.array(array)
    changed[index] = value
    return changed


@functools.lru_cache(maxsize=None)
def _noise_function(ticks: int, sub_ticks: int, n_motors: int):
    return jax.jit(functools.partial(loop.current_noise, ticks=ticks, sub_ticks=sub_ticks, n_motors=n_motors))
