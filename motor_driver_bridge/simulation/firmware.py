"""The closed-loop stepper driver's firmware (seed 5.4), one per motor, vectorised over drivers.

Every position tick (1 kHz): read the encoder, run the Kalman observer, take the target from
the setpoint interpolator (or hold, or the HALT ramp, or a direct current command), run the
position PID (or velocity PI) with velocity, acceleration and friction feedforward into the q
current target cur_cmd, and step the state machine (watchdog, setpoint gap, hold-then-disable).
Every current tick (10 kHz): the d/q PI current loops write the PWM voltage.

The firmware knows only its configured (nominal) R, L, ke and gains, never the true plant.
States and fault bits are the protocol's (motor_driver_bridge.protocol.State, Fault).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from machine_models.friction import SMOOTH_RAD_S, coulomb_friction_force
from machine_models.inverse_model import Plant
from machine_models.loop_tuning import actuator_inertia, current_loop_gains, position_loop_gains
from machine_models.motor import dq_current_bounds
from machine_models.params import MotorParams
from motor_driver_bridge.protocol import (DISABLE_AT_ONCE, HOLD_THEN_DISABLE, PULLS_FAULT_LINE, SUPPLY_MAX_FRACTION,
                                          SUPPLY_MIN_FRACTION, Fault, LoopMode, State)
from motor_driver_bridge.simulation.observer import ObserverState, observe, steady_state_gain
from motor_driver_bridge.simulation.phasor import rotate_back
from motor_driver_bridge.simulation.spline import Reference, interpolate

VOLTAGE_HEADROOM = 0.95    # the q current target is held to what 95% of the supply drives
# OVER_CURRENT above 1.25 x current_limit_a (protocol spec 9.3): the targets never exceed the
# limit, so only a fault (a loop that lost the current, a shorted or misconfigured winding)
# reaches the trip; it lies below the H-bridge's own limit (SimulationOptions.bridge_limit_ratio
# 1.3), which would otherwise hold the current under the trip
OVER_CURRENT_RATIO = 1.25


@dataclass(frozen=True)
class DriverSettings:
    """What the host configures on one driver: the protocol's CONFIGURE fields, plus the
    feedforward gains and observer bandwidth the firmware needs and the over-current trip."""
    resistance_ohm: float
    inductance_h: float
    ke_v_s_per_rad: float
    pole_pairs: int
    current_bandwidth_hz: float = 1000.0
    current_kp: float = 0.0            # V/A; 0 with current_ki 0: kp = wc L, ki = wc R
    current_ki: float = 0.0            # V/(A s)
    position_kp: float = 0.0           # A/rad
    position_ki: float = 0.0           # A/(rad s)
    position_kd: float = 0.0           # A/(rad/s)
    velocity_kp: float = 0.0           # A/(rad/s)
    velocity_ki: float = 0.0           # A/rad
    ff_inertia_a_s2_per_rad: float = 0.0   # A per rad/s^2 of target acceleration
    ff_viscous_a_s_per_rad: float = 0.0    # A per rad/s of target velocity
    ff_coulomb_a: float = 0.0              # A against Coulomb friction, signed by target velocity
    current_limit_a: float = 2.5
    over_current_a: float = 0.0        # measured |i| beyond this: OVER_CURRENT; 0: off
    supply_nominal_v: float = 24.0
    supply_min_v: float = 10.0
    supply_max_v: float = 30.0
    halt_decel_rad_s2: float = 2000.0
    setpoint_interval_us: int = 1000
    watchdog_timeout_ms: int = 0       # no host contact for this long while enabled; 0: off
    hold_time_ms: int = 500            # fault reaction: hold this long, then disable
    hold_on_fault: bool = False        # protocol 1.2 HOLD_ON_FAULT: hold until cleared (gravity axes)
    brake: bool = False                # protocol 1.2 BRAKE: a power-off brake holds the rotor while DISABLED
    fault_line: bool = False           # protocol 1.4 FAULT_LINE: wired to the machine's shared fault line
    loop_mode: int = LoopMode.POSITION
    observer_bandwidth_hz: float = 250.0   # the Kalman filter's natural frequency (observer.py)
    decoupling: bool = True            # feed forward -w_e L i_q*, w_e L i_d* + ke w (section on current_loop)

    def current_gains(self) -> tuple[float, float]:
        """(kp, ki) of the current PI: as set, or kp = wc L, ki = wc R from the nominal R, L.

        The seed (5.4) writes kp = R, ki = wc L: swapped; machine_models.loop_tuning has it right."""
        if self.current_kp == 0.0 and self.current_ki == 0.0:
            kp, ki = current_loop_gains(self, self.current_bandwidth_hz)
            return float(kp), float(ki)
        return self.current_kp, self.current_ki

    def problem(self) -> str | None:
        """Name of the first invalid field, None when every value is usable."""
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, float) and not math.isfinite(value):
                return item.name
        checks = {
            "resistance_ohm": self.resistance_ohm > 0, "inductance_h": self.inductance_h > 0,
            "pole_pairs": self.pole_pairs >= 1, "current_bandwidth_hz": self.current_bandwidth_hz > 0,
            "current_limit_a": self.current_limit_a > 0, "over_current_a": self.over_current_a >= 0,
            "supply_min_v": 0 <= self.supply_min_v < self.supply_max_v,
            "halt_decel_rad_s2": self.halt_decel_rad_s2 > 0,
            "setpoint_interval_us": self.setpoint_interval_us > 0,
            "watchdog_timeout_ms": self.watchdog_timeout_ms >= 0, "hold_time_ms": self.hold_time_ms >= 0,
            "loop_mode": self.loop_mode in set(LoopMode),
            "observer_bandwidth_hz": self.observer_bandwidth_hz > 0,
        }
        return next((name for name, ok in checks.items() if not ok), None)


def reflected_friction(plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """(Coulomb N*m, viscous N*m s/rad) each actuator feels when it alone moves."""
    jac = np.abs(np.linalg.pinv(np.asarray(plant.kinematics.matrix)))   # |dx / dtheta|
    axes, motors = plant.axes, plant.motors
    coulomb = np.asarray(motors.coulomb_friction_nm) + jac.T @ np.asarray(axes.coulomb_friction_n)
    viscous = np.asarray(motors.kd_nm_s_per_rad) + (jac.T ** 2) @ np.asarray(axes.viscous_friction_n_s_per_m)
    return coulomb, viscous


def default_settings(nominal: Plant, position_bandwidth_hz: float, current_bandwidth_hz: float,
                     setpoint_interval_us: int) -> list[DriverSettings]:
    """Settings a host would derive from the nominal (planner's) model, one per driver.

    Position PID and velocity PI by pole placement (machine_models.loop_tuning.position_loop_gains);
    feedforward: inertia J / kt, the actuator's own friction over kt."""
    motors = nominal.motors
    inertia = actuator_inertia(nominal.kinematics.matrix, nominal.axes.moving_mass_kg,
                               nominal.motors.rotor_inertia_kg_m2)
    coulomb, viscous = reflected_friction(nominal)
    settings = []
    for k in range(len(inertia)):
        kt = float(motors.kt_nm_per_a[k])
        per_amp = inertia[k] / kt
        limit = float(motors.current_limit_a[k])
        settings.append(DriverSettings(
            resistance_ohm=float(motors.resistance_ohm[k]), inductance_h=float(motors.inductance_h[k]),
            ke_v_s_per_rad=float(motors.ke_v_s_per_rad[k]), pole_pairs=int(motors.pole_pairs[k]),
            current_bandwidth_hz=current_bandwidth_hz,
            **{name: float(gain) for name, gain in position_loop_gains(inertia[k], kt, position_bandwidth_hz).items()},
            ff_inertia_a_s2_per_rad=per_amp, ff_viscous_a_s_per_rad=viscous[k] / kt,
            ff_coulomb_a=coulomb[k] / kt, current_limit_a=limit, over_current_a=OVER_CURRENT_RATIO * limit,
            supply_nominal_v=float(motors.supply_voltage_v[k]),
            supply_min_v=SUPPLY_MIN_FRACTION * float(motors.supply_voltage_v[k]),
            supply_max_v=SUPPLY_MAX_FRACTION * float(motors.supply_voltage_v[k]),
            setpoint_interval_us=setpoint_interval_us))
    return settings


def changed(settings: DriverSettings, **changes) -> DriverSettings:
    """settings with changes applied; ValueError names an unknown or invalid field."""
    known = {item.name for item in fields(DriverSettings)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise ValueError(f"unknown driver setting(s): {', '.join(unknown)}")
    updated = replace(settings, **changes)
    problem = updated.problem()
    if problem is not None:
        raise ValueError(f"driver setting {problem}: invalid value {getattr(updated, problem)!r}")
    return updated


class FirmwareConfig(NamedTuple):
    """Per-driver arrays (n_drivers,) the jitted loops read: DriverSettings, resolved."""
    resistance_ohm: jnp.ndarray
    inductance_h: jnp.ndarray
    ke_v_s_per_rad: jnp.ndarray
    pole_pairs: jnp.ndarray
    current_kp: jnp.ndarray
    current_ki: jnp.ndarray
    current_tracking: jnp.ndarray  # 1/s: the PI integrators' anti-windup tracking rate, ki / kp
    position_kp: jnp.ndarray
    position_ki: jnp.ndarray
    position_kd: jnp.ndarray
    velocity_kp: jnp.ndarray
    velocity_ki: jnp.ndarray
    ff_inertia: jnp.ndarray
    ff_viscous: jnp.ndarray
    ff_coulomb: jnp.ndarray
    current_limit_a: jnp.ndarray
    over_current_a: jnp.ndarray
    supply_min_v: jnp.ndarray
    supply_max_v: jnp.ndarray
    halt_decel: jnp.ndarray
    watchdog_ticks: jnp.ndarray    # 0: off
    hold_ticks: jnp.ndarray
    hold_forever: jnp.ndarray      # bool: HOLD_ON_FAULT, HOLDING ends only when the faults are cleared
    brake: jnp.ndarray             # bool: the motor has a power-off brake
    fault_line: jnp.ndarray        # bool: wired to the machine's fault line
    velocity_loop: jnp.ndarray     # bool
    decoupling: jnp.ndarray        # 1.0 or 0.0
    observer_gain: jnp.ndarray     # (n_drivers, 3)


def firmware_config(settings: list[DriverSettings], position_period_s: float) -> FirmwareConfig:
    def column(name):
        return jnp.asarray([float(getattr(s, name)) for s in settings])
    gains = np.array([s.current_gains() for s in settings])
    period_ms = position_period_s * 1e3
    # back-calculation tracks with the PI's own time constant kp / ki (= L / R with the default
    # gains); a PI without kp (pure I) tracks within one current tick
    tracking = np.where(gains[:, 0] > 0, gains[:, 1] / np.where(gains[:, 0] > 0, gains[:, 0], 1.0), 1e12)
    return FirmwareConfig(
        resistance_ohm=column("resistance_ohm"), inductance_h=column("inductance_h"),
        ke_v_s_per_rad=column("ke_v_s_per_rad"),
        pole_pairs=column("pole_pairs"), current_kp=jnp.asarray(gains[:, 0]),
        current_ki=jnp.asarray(gains[:, 1]), current_tracking=jnp.asarray(tracking),
        position_kp=column("position_kp"),
        position_ki=column("position_ki"), position_kd=column("position_kd"),
        velocity_kp=column("velocity_kp"), velocity_ki=column("velocity_ki"),
        ff_inertia=column("ff_inertia_a_s2_per_rad"), ff_viscous=column("ff_viscous_a_s_per_rad"),
        ff_coulomb=column("ff_coulomb_a"), current_limit_a=column("current_limit_a"),
        over_current_a=column("over_current_a"), supply_min_v=column("supply_min_v"),
        supply_max_v=column("supply_max_v"), halt_decel=column("halt_decel_rad_s2"),
        watchdog_ticks=jnp.asarray([math.ceil(s.watchdog_timeout_ms / period_ms) for s in settings]),
        hold_ticks=jnp.asarray([math.ceil(s.hold_time_ms / period_ms) for s in settings]),
        hold_forever=jnp.asarray([bool(s.hold_on_fault) for s in settings]),
        brake=jnp.asarray([bool(s.brake) for s in settings]),
        fault_line=jnp.asarray([bool(s.fault_line) for s in settings]),
        velocity_loop=jnp.asarray([s.loop_mode == LoopMode.VELOCITY for s in settings]),
        decoupling=jnp.asarray([1.0 if s.decoupling else 0.0 for s in settings]),
        observer_gain=jnp.asarray(np.array([steady_state_gain(position_period_s, s.observer_bandwidth_hz)
                                            for s in settings])))


class FirmwareState(NamedTuple):
    mode: jnp.ndarray              # int32 State
    faults: jnp.ndarray            # int32 Fault bits, latched
    observer: ObserverState
    reference: Reference           # the targets of the last position tick
    hold_position: jnp.ndarray     # rad: the target of IDLE and HOLDING
    loop_integral: jnp.ndarray     # A: the position (or velocity) loop's integral term
    since_contact: jnp.ndarray     # int32 position ticks since the host was last heard
    hold_elapsed: jnp.ndarray      # int32 position ticks spent HOLDING
    command_ticks: jnp.ndarray     # int32 position ticks left of a current or voltage command
    command_d: jnp.ndarray         # CURRENT: id target, A; MEASURING: vd, V
    command_q: jnp.ndarray         # CURRENT: iq target, A; MEASURING: vq, V
    integral_d: jnp.ndarray        # current PI integrators, V
    integral_q: jnp.ndarray
    voltage_d: jnp.ndarray         # the last PWM voltage written, firmware frame, V
    voltage_q: jnp.ndarray
    brake_angle: jnp.ndarray       # rad: where a brake engaged (observed position when DISABLED began)
    braking: jnp.ndarray           # int32 1: the brake held the rotor in the last tick


def initial_state(position) -> FirmwareState:
    """All drivers DISABLED at rest at the given actuator positions (the machine starts homed)."""
    zeros = jnp.zeros_like(position)
    count = jnp.zeros(position.shape, dtype=jnp.int32)
    return FirmwareState(mode=count + State.DISABLED, faults=count,
                         observer=ObserverState(position, zeros, zeros),
                         reference=Reference(position, zeros, zeros, zeros), hold_position=position,
                         loop_integral=zeros, since_contact=count, hold_elapsed=count, command_ticks=count,
                         command_d=zeros, command_q=zeros, integral_d=zeros, integral_q=zeros,
                         voltage_d=zeros, voltage_q=zeros, brake_angle=position, braking=count)


class StreamWindow(NamedTuple):
    """The streamed samples a chunk of ticks can reach, per driver (inputs of one jitted call;
    all float, so that the host fills one packed vector in place)."""
    samples: jnp.ndarray        # (window, n, 3): position rad, velocity rad/s, acceleration rad/s^2
    valid: jnp.ndarray          # (n,) samples held from the window start
    final: jnp.ndarray          # (n,) 1.0: the last held sample ends the stream
    present: jnp.ndarray        # (n,) 1.0: a stream is active
    first_t: jnp.ndarray        # (n,) the chunk's first tick in sample units from the window start
    step: jnp.ndarray           # (n,) samples per position tick
    interval: jnp.ndarray       # (n,) s between samples


def holding(position) -> Reference:
    zeros = jnp.zeros_like(position)
    return Reference(position, zeros, zeros, zeros)


def choose(mask, a: Reference, b: Reference) -> Reference:
    return Reference(*(jnp.where(mask, x, y) for x, y in zip(a, b)))


def stopping_ramp(reference: Reference, decel, period_s) -> tuple[Reference, jnp.ndarray]:
    """HALT: the velocity target runs down to 0 at decel; returns (targets, stopped)."""
    speed = reference.velocity
    slower = speed - jnp.sign(speed) * jnp.minimum(jnp.abs(speed), decel * period_s)
    position = reference.position + 0.5 * (speed + slower) * period_s
    accel = (slower - speed) / period_s
    return Reference(position, slower, accel, jnp.zeros_like(speed)), slower == 0.0


def stream_targets(window: StreamWindow, tick):
    """(targets, due, inside, at_end) of every driver's stream at the chunk's tick."""
    u = window.first_t + tick * window.step
    segment = jnp.floor(u)
    positions = window.samples[:, :, 0]
    inside_window = jnp.clip(segment, 0, positions.shape[0] - 2).astype(jnp.int32)
    targets = interpolate(positions, window.samples[:, :, 1], window.samples[:, :, 2], inside_window,
                          u - segment, window.interval)
    due = (window.present > 0.5) & (u >= 0.0)
    inside = due & (segment + 1 < window.valid)
    last_index = jnp.maximum(window.valid - 1, 0).astype(jnp.int32)
    last = jnp.take_along_axis(positions, last_index[None, :], axis=0)[0]
    return targets, last, due, inside


class TickPlan(NamedTuple):
    """What the position tick hands to the current ticks that follow it."""
    target_d: jnp.ndarray      # A
    target_q: jnp.ndarray      # A: cur_cmd, the position loop's output or the CURRENT target
    held_q: jnp.ndarray        # A: target_q held to what the supply drives: the q PI's target
    bridges_on: jnp.ndarray    # 1.0 or 0.0
    open_loop: jnp.ndarray     # 1.0 in MEASURING: the PI is off, open_d/q are written
    open_d: jnp.ndarray        # V
    open_q: jnp.ndarray        # V
    feed_d: jnp.ndarray        # V: the d-q decoupling and back-EMF feedforward, from the targets
    feed_q: jnp.ndarray        #    and the observer's speed (0 with decoupling off)
    brake_on: jnp.ndarray      # 1.0: the brake holds the rotor (a braked driver while DISABLED)
    brake_angle: jnp.ndarray   # rad: where it holds it


def new_faults(state: FirmwareState, config: FirmwareConfig, supply_v, since_contact):
    """Fault bits raised this tick by the supply, the watchdog and the fault line (latched with
    the old ones)."""
    faults = state.faults | jnp.where(supply_v < config.supply_min_v, Fault.UNDER_VOLTAGE, 0)
    faults = faults | jnp.where(supply_v > config.supply_max_v, Fault.OVER_VOLTAGE, 0)
    silent = ((state.mode != State.DISABLED) & (config.watchdog_ticks > 0)
              & (since_contact >= config.watchdog_ticks))
    return faults | jnp.where(silent, Fault.WATCHDOG_TIMEOUT, 0) | line_faults(state, config)


def line_faults(state: FirmwareState, config: FirmwareConfig):
    """FAULT_LINE for every wired driver that moves while another wired driver has a fault of
    its own (as of the last tick: the line's 1 ms). On a machine whose axes mix several motors
    (CoreXY) one motor stopping by itself while the others go on leaves the path at once: a
    driver whose host fell silent holds after its watchdog, and nobody could tell the others
    before their own deadlines (a second). A driver at rest ignores the line, so a driver can
    be cleared and enabled while another is still faulted; it then holds as soon as it moves."""
    pulled = jnp.any(config.fault_line & ((state.faults & PULLS_FAULT_LINE) != 0))
    moving = (state.mode == State.STREAMING) | (state.mode == State.STOPPING)
    return jnp.where(config.fault_line & moving & pulled, Fault.FAULT_LINE, 0)


def follow_stream(mode, faults, hold_position, window: StreamWindow, tick):
    """IDLE -> STREAMING when the first sample is due, -> IDLE on the final sample (holding it);
    a due sample that is missing is a SETPOINT_GAP. Returns (mode, faults, hold, targets)."""
    streamed, last, due, inside = stream_targets(window, tick)
    final, present = window.final > 0.5, window.present > 0.5
    starts = ((mode == State.IDLE) | (mode == State.STREAMING)) & due
    ended = starts & ~inside & final
    starved = (starts & ~inside & ~final) | ((mode == State.STREAMING) & ~present)
    mode = jnp.where(starts & inside, State.STREAMING, jnp.where(ended, State.IDLE, mode))
    faults = faults | jnp.where(starved, Fault.SETPOINT_GAP, 0)
    return mode, faults, jnp.where(ended, last, hold_position), streamed


def react_to_faults(mode, faults, hold_position, hold_elapsed, observed_position, hold_ticks, hold_forever):
    """Hold-then-disable faults (EMERGENCY_STOP among them) hold where the rotor is, then disable
    after hold_ticks unless the driver holds forever (HOLD_ON_FAULT: a gravity-loaded axis);
    hardware faults disable at once. Returns (mode, hold_position, hold_elapsed)."""
    enter_hold = (((faults & HOLD_THEN_DISABLE) != 0) & (mode != State.DISABLED) & (mode != State.HOLDING))
    hold_position = jnp.where(enter_hold, observed_position, hold_position)
    hold_elapsed = jnp.where(enter_hold, 0, hold_elapsed + (mode == State.HOLDING))
    mode = jnp.where(enter_hold, State.HOLDING, mode)
    let_go = (mode == State.HOLDING) & (hold_elapsed >= hold_ticks) & ~hold_forever
    mode = jnp.where(let_go, State.DISABLED, mode)
    return jnp.where((faults & DISABLE_AT_ONCE) != 0, State.DISABLED, mode), hold_position, hold_elapsed


def position_tick(state: FirmwareState, config: FirmwareConfig, window: StreamWindow, tick,
                  measured_position, supply_v, contact, period_s) -> tuple[FirmwareState, TickPlan]:
    """The 1 kHz part of the firmware: observer, state machine, targets, position loop."""
    observer = observe(state.observer, measured_position, config.observer_gain, period_s)
    since_contact = jnp.where(contact, 0, state.since_contact + 1)
    faults = new_faults(state, config, supply_v, since_contact)
    mode, faults, hold_position, streamed = follow_stream(state.mode, faults, state.hold_position, window, tick)
    ramp, stopped = stopping_ramp(state.reference, config.halt_decel, period_s)
    halted = (mode == State.STOPPING) & stopped
    hold_position = jnp.where(halted, ramp.position, hold_position)
    mode = jnp.where(halted, State.IDLE, mode)
    mode, hold_position, hold_elapsed = react_to_faults(mode, faults, hold_position, state.hold_elapsed,
                                                        observer.position, config.hold_ticks,
                                                        config.hold_forever)
    commanding = state.command_ticks > 0
    # an open-loop voltage command ends with the phases off; a current command ends at 0 A
    mode = jnp.where((mode == State.MEASURING) & ~commanding, State.DISABLED, mode)

    disabled = mode == State.DISABLED
    # a power-off brake engages where the rotor is when the bridges go off (by the firmware or a
    # DISABLE), and lets go on ENABLE
    braking = config.brake & disabled
    brake_angle = jnp.where(braking & (state.braking == 0), observer.position, state.brake_angle)
    hold_position = jnp.where(disabled, observer.position, hold_position)
    reference = choose(mode == State.STREAMING, streamed,
                       choose(mode == State.STOPPING, ramp, holding(hold_position)))
    position_mode = ~disabled & (mode != State.CURRENT) & (mode != State.MEASURING)
    loop_current, loop_integral = position_loop(config, reference, observer, state.loop_integral, period_s)
    direct = (mode == State.CURRENT) & commanding
    limit = config.current_limit_a
    open_loop = (mode == State.MEASURING) & commanding
    target_d = jnp.where(direct, jnp.clip(state.command_d, -limit, limit), 0.0)
    wanted_q = jnp.where(position_mode, loop_current, jnp.where(direct, jnp.clip(state.command_q, -limit, limit), 0.0))
    held_q, feed_d, feed_q = current_references(config, target_d, wanted_q, observer.velocity, supply_v)
    plan = TickPlan(target_d=target_d, target_q=wanted_q, held_q=held_q,
                    bridges_on=jnp.where(disabled, 0.0, 1.0), open_loop=jnp.where(open_loop, 1.0, 0.0),
                    open_d=jnp.where(open_loop, state.command_d, 0.0),
                    open_q=jnp.where(open_loop, state.command_q, 0.0), feed_d=feed_d, feed_q=feed_q,
                    brake_on=jnp.where(braking, 1.0, 0.0), brake_angle=brake_angle)
    new_state = state._replace(
        mode=mode, faults=faults, observer=observer, reference=reference, hold_position=hold_position,
        loop_integral=jnp.where(position_mode, loop_integral, 0.0), since_contact=since_contact,
        hold_elapsed=hold_elapsed, command_ticks=jnp.maximum(state.command_ticks - 1, 0),
        command_d=jnp.where(commanding, state.command_d, 0.0),
        command_q=jnp.where(commanding, state.command_q, 0.0), brake_angle=brake_angle,
        braking=braking.astype(state.braking.dtype))
    return new_state, plan


def position_loop(config: FirmwareConfig, reference: Reference, observer: ObserverState, integral, period_s):
    """cur_cmd (A) and the new integral term: PID on position (or PI on velocity) plus
    feedforward, clipped to the current limit; the integral stops while the output saturates
    in the direction it would push (anti-windup) and never alone exceeds the limit."""
    error = reference.position - observer.position
    speed_error = reference.velocity - observer.velocity
    feedforward = (config.ff_inertia * reference.accel
                   + coulomb_friction_force(config.ff_coulomb, config.ff_viscous, reference.velocity, SMOOTH_RAD_S))
    pid = config.position_kp * error + config.position_kd * speed_error
    pi = config.velocity_kp * speed_error
    unclipped = jnp.where(config.velocity_loop, pi, pid) + integral + feedforward
    limit = config.current_limit_a
    growth = jnp.where(config.velocity_loop, config.velocity_ki * speed_error, config.position_ki * error) * period_s
    winding_up = (jnp.abs(unclipped) >= limit) & (jnp.sign(growth) == jnp.sign(unclipped))
    integral = jnp.clip(jnp.where(winding_up, integral, integral + growth), -limit, limit)
    return jnp.clip(unclipped, -limit, limit), integral


def measure_current(current_d, current_q, error_cos, error_sin, noise_d, noise_q):
    """The firmware's dq currents: the true ones seen in its frame (turned by the commutation
    error, the encoder's error times the pole pairs) plus sensor noise."""
    measured_d, measured_q = rotate_back(current_d, current_q, error_cos, error_sin)
    return measured_d + noise_d, measured_q + noise_q


def current_references(config: FirmwareConfig, target_d, target_q, speed, supply_v):
    """(q current target, d feedforward V, q feedforward V) for the current ticks of one
    position tick, at the observer's speed and the measured supply.

    The q target is held to what the supply can drive in steady state at this speed with the
    d target (machine_models.motor.dq_current_bounds on the nominal R, L, ke, within
    VOLTAGE_HEADROOM of the supply, which leaves the PI room to regulate). Near the no-load speed
    a stepper's reactance takes most of the voltage (w_e L = 22 ohm at 150 rad/s on 3 mH and 50
    pole pairs), so beyond that bound neither driving nor braking current can be held: asked
    for anyway, the loops saturate with the q error at its largest, and the voltage they then
    write rings the winding at w_e into a trip. The decoupling feedforward is computed from these
    targets, not the measured currents: a measured q current the saturated loop lost would feed
    back through -w_e L i_q into the d voltage and starve q further."""
    nominal = MotorParams(config.resistance_ohm, config.inductance_h, config.pole_pairs, config.ke_v_s_per_rad,
                          0.0, 0.0, 0.0, 0.0, supply_v, config.current_limit_a)
    lower, upper = dq_current_bounds(nominal, speed, target_d, VOLTAGE_HEADROOM * supply_v)
    target_q = jnp.clip(target_q, lower, upper)
    reactance = config.pole_pairs * speed * config.inductance_h
    feed_d = -config.decoupling * reactance * target_q
    feed_q = config.decoupling * (reactance * target_d + config.ke_v_s_per_rad * speed)
    return target_q, feed_d, feed_q


def current_loop(config: FirmwareConfig, plan: TickPlan, measured_d, measured_q, integral_d, integral_q,
                 supply_v, bridges_on, dt):
    """One 10 kHz tick of the d/q PI loops: (v_d, v_q, integral_d, integral_q), firmware frame.

    PI plus the plan's feedforward. |v| <= supply (the PWM limit): a longer vector is scaled
    back whole, keeping the direction the two loops asked for (giving d priority would let a
    large d demand take all the voltage and leave q none against the back-EMF). Anti-windup by
    back-calculation at the tracking rate ki / kp: while the clamp acts, each integrator
    settles on the voltage actually written less the feedforward, never on minus the
    proportional term, and it is clamped to the supply, so that it cannot run away and hands
    back a voltage the winding can take when saturation ends. MEASURING writes its commanded
    voltages with the PI off."""
    error_d, error_q = plan.target_d - measured_d, plan.held_q - measured_q
    closed_d = config.current_kp * error_d + integral_d + plan.feed_d
    closed_q = config.current_kp * error_q + integral_q + plan.feed_q
    wanted_d = closed_d + plan.open_loop * (plan.open_d - closed_d)
    wanted_q = closed_q + plan.open_loop * (plan.open_q - closed_q)
    length2 = wanted_d * wanted_d + wanted_q * wanted_q
    scale = jnp.minimum(1.0, supply_v * jax.lax.rsqrt(jnp.maximum(length2, 1e-30)))
    voltage_d, voltage_q = scale * wanted_d, scale * wanted_q
    keep = bridges_on * (1.0 - plan.open_loop)
    tracking = jnp.minimum(config.current_tracking * dt, 1.0)
    integral_d = integral_d + config.current_ki * dt * error_d + tracking * (voltage_d - wanted_d)
    integral_q = integral_q + config.current_ki * dt * error_q + tracking * (voltage_q - wanted_q)
    integral_d = keep * jnp.clip(integral_d, -supply_v, supply_v)
    integral_q = keep * jnp.clip(integral_q, -supply_v, supply_v)
    return voltage_d * bridges_on, voltage_q * bridges_on, integral_d, integral_q
