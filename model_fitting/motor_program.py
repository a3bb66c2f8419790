"""The motor test (seed 5.5.1): a program of constant-current steps on a flywheel of known inertia.

Each level is held long enough for the rotor to reach its terminal velocity (where back-EMF and
damping leave the driver no more current to give), in both directions, from the weakest current
that turns the rotor reliably up to the current limit. Every step starts from rest and is
followed by a coast to rest at 0 A: reversing at speed would brake against the back-EMF, where
holding the current needs more voltage than the supply has (w_e L I alone is 59 V at 158 rad/s
and 2.5 A on a 3 mH stepper), so the current escapes regulation; the coasts also give clean
friction-only decelerations for kd. How long each step lasts comes from the nominal motor
model: the rotor's speed is rolled out with machine_models.motor (rotor_acceleration, the
current clipped to current_bounds at each speed), and a step lasts its settling time times a
margin.
"""
from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import jax
import jax.numpy as jnp
import numpy as np

from machine_models.config import MachineConfig
from machine_models.friction import SMOOTH_RAD_S
from machine_models.motor import current_bounds, rotor_acceleration
from machine_models.params import MotorParams
from model_fitting.characterisation import finite_positive, motor_index, one_motor, refuse_if

BREAKAWAY_FACTOR = 1.2     # a level must beat Coulomb friction by 20% to turn the rotor at all
LOWEST_LEVEL_FACTOR = 2.0  # the default lowest level: twice the breakaway current
DEFAULT_LEVELS = 4
STEP_ROUNDING_S = 0.1
MIN_STEP_S = 0.2
REST_RAD_S = 0.5           # coasting has ended below this speed


@dataclass(frozen=True)
class CurrentStep:
    iq_a: float
    duration_s: float


@dataclass(frozen=True)
class MotorTest:
    """What the runner commands (steps, in order) and what the fit needs to know."""
    motor: str
    flywheel_inertia_kg_m2: float
    total_inertia_kg_m2: float            # rotor (nominal, measured) + flywheel
    steps: tuple[CurrentStep, ...]
    predicted_terminal_rad_s: tuple[float, ...]   # per step, nominal model (0 for the coasts)

    def as_dict(self) -> dict:
        return asdict(self)


def with_inertia(motor: MotorParams, inertia_kg_m2: float) -> MotorParams:
    """The motor as it turns the flywheel: its rotor inertia replaced by rotor + flywheel."""
    return motor._replace(rotor_inertia_kg_m2=inertia_kg_m2)


def breakaway_current(motor: MotorParams) -> float:
    """The current whose torque just equals the rotor's Coulomb friction, A."""
    return motor.coulomb_friction_nm / motor.kt_nm_per_a


def default_levels(motor: MotorParams, count: int = DEFAULT_LEVELS) -> list[float]:
    """Geometric from twice the breakaway current (or 2% of the limit) up to the current limit:
    the low levels settle where damping, not back-EMF, stops the rotor, which separates kd."""
    limit = motor.current_limit_a
    low = LOWEST_LEVEL_FACTOR * breakaway_current(motor) or 0.02 * limit
    return [float(level) for level in np.geomspace(min(low, limit), limit, count)]


def stable_time_step(motor: MotorParams) -> float:
    """Euler step for the rollout: half the inverse of the stiffest damping rate (the tanh band
    of Coulomb friction, kd, and the back-EMF's kt ke / R), at most 1 ms."""
    damping = (motor.coulomb_friction_nm / SMOOTH_RAD_S + motor.kd_nm_s_per_rad
               + motor.kt_nm_per_a * motor.ke_v_s_per_rad / motor.resistance_ohm)
    return min(1e-3, 0.5 * motor.rotor_inertia_kg_m2 / damping)


@functools.partial(jax.jit, static_argnames="count")
def speed_rollout(motor: MotorParams, iq, speed, dt, count: int):
    """Rotor speeds (count,) after each of count Euler steps of dt under a current command iq,
    the current clipped to what the supply can drive at each speed."""
    def step(w, _):
        lower, upper = current_bounds(motor, w)
        w = w + dt * rotor_acceleration(motor, jnp.clip(iq, lower, upper), w)
        return w, w
    return jax.lax.scan(step, jnp.asarray(speed, dtype=float), None, length=count)[1]


def settling_index(trace: np.ndarray, tolerance: float) -> int:
    """First index from which the trace stays within tolerance (relative, at least
    REST_RAD_S) of its final value."""
    final = trace[-1]
    band = max(tolerance * abs(final), REST_RAD_S)
    outside = np.nonzero(np.abs(trace - final) > band)[0]
    return 0 if len(outside) == 0 else int(outside[-1]) + 1


def rounded_duration(seconds: float) -> float:
    return round(max(MIN_STEP_S, math.ceil(seconds / STEP_ROUNDING_S) * STEP_ROUNDING_S), 6)


def _level_reasons(levels, motor: MotorParams) -> list[str]:
    if not levels:
        return ["levels_a must hold at least one current"]
    reasons = []
    breakaway = BREAKAWAY_FACTOR * breakaway_current(motor)
    for level in levels:
        reason = finite_positive("each level", abs(level) if isinstance(level, (int, float)) else level)
        if reason:
            reasons += reason
        elif abs(level) > motor.current_limit_a:
            reasons.append(f"level {level:g} A exceeds the current limit {motor.current_limit_a:g} A")
        elif abs(level) < breakaway:
            reasons.append(f"level {level:g} A is below {breakaway:.3g} A, which the rotor's Coulomb "
                           "friction needs to turn it reliably")
    return reasons


def motor_test(machine: MachineConfig, motor: str, flywheel_inertia_kg_m2: float,
               levels_a: list[float] | None = None, settle_tolerance: float = 0.02, margin: float = 1.5,
               max_step_s: float = 20.0, max_speed_rad_s: float | None = None) -> MotorTest:
    """The flywheel current-step program for one motor: per level +level, coast, -level, coast.

    Refused (RoutineError, every reason): a non-positive inertia, levels beyond the current
    limit or too weak to turn the rotor, a level whose rotor does not settle within max_step_s,
    a predicted terminal speed above max_speed_rad_s (the flywheel's rating)."""
    index = motor_index(machine, motor)
    nominal = one_motor(machine.motors, index)
    reasons = finite_positive("flywheel_inertia_kg_m2", flywheel_inertia_kg_m2)
    reasons += finite_positive("max_step_s", max_step_s)
    if not (isinstance(settle_tolerance, float) and 0 < settle_tolerance < 0.5):
        reasons.append(f"settle_tolerance must be in (0, 0.5), got {settle_tolerance!r}")
    if not (isinstance(margin, (int, float)) and margin >= 1):
        reasons.append(f"margin must be >= 1, got {margin!r}")
    if max_speed_rad_s is not None:
        reasons += finite_positive("max_speed_rad_s", max_speed_rad_s)
    levels = default_levels(nominal) if levels_a is None else list(levels_a)
    reasons += _level_reasons(levels, nominal)
    refuse_if("motor test", reasons)

    inertia = nominal.rotor_inertia_kg_m2 + float(flywheel_inertia_kg_m2)
    bench = with_inertia(nominal, inertia)
    commands = [command for level in levels for command in (abs(level), 0.0, -abs(level), 0.0)]
    steps, terminals = _timed_steps(bench, commands, settle_tolerance, margin, max_step_s, reasons)
    if max_speed_rad_s is not None:
        reasons += [f"level {s.iq_a:g} A is predicted to reach {abs(w):.0f} rad/s, above max_speed_rad_s "
                    f"{max_speed_rad_s:g}" for s, w in zip(steps, terminals) if abs(w) > max_speed_rad_s]
    refuse_if("motor test", reasons)
    return MotorTest(motor, float(flywheel_inertia_kg_m2), inertia, tuple(steps), tuple(terminals))


def _timed_steps(bench: MotorParams, commands, tolerance, margin, max_step_s, reasons):
    """Each command's duration and terminal speed from the nominal rollout, in program order
    (each step starts from where the one before settled); problems go to reasons."""
    dt = stable_time_step(bench)
    count = int(math.ceil(max_step_s / dt))
    speed, steps, terminals = 0.0, [], []
    for iq in commands:
        trace = np.asarray(speed_rollout(bench, iq, speed, dt, count))
        settle = settling_index(trace, tolerance)
        if settle > 0.8 * count:
            reasons.append(f"level {iq:g} A does not settle within max_step_s {max_step_s:g} s")
        steps.append(CurrentStep(float(iq), rounded_duration(margin * settle * dt)))
        terminals.append(float(trace[-1]))
        speed = trace[-1]
    return steps, terminals
