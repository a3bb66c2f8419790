"""What the characterisation routines have in common, and the smallest of them: the R/L
self-measurement request (seed 5.8.5, driver protocol section 8.4).

Every routine is checked before anything moves: RoutineError carries every reason at once,
so one refusal tells the operator all that is wrong.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from machine_models.config import MachineConfig
from machine_models.params import MotorParams

# R ramp: by default stop at 40% of the current limit (enough current for a clean V/I, little
# heat), and allow up to 4x the voltage the nominal R needs for it (R may be well off nominal).
RL_CURRENT_FRACTION = 0.4
RL_VOLTAGE_HEADROOM = 4.0


class RoutineError(ValueError):
    """A routine's parameters are refused; reasons lists each problem."""

    def __init__(self, routine: str, reasons: list[str]):
        self.routine = routine
        self.reasons = list(reasons)
        super().__init__(f"{routine} refused: " + "; ".join(self.reasons))


def refuse_if(routine: str, reasons: list[str]) -> None:
    if reasons:
        raise RoutineError(routine, reasons)


def finite_positive(name: str, value) -> list[str]:
    """[] when value is a finite number > 0, else the reason."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        return [f"{name} must be a finite number > 0, got {value!r}"]
    return []


def motor_index(machine: MachineConfig, motor: str) -> int:
    if motor not in machine.actuator_names:
        raise RoutineError("routine", [f"no motor {motor!r} in {machine.name} "
                                       f"(motors: {', '.join(machine.actuator_names)})"])
    return machine.actuator_names.index(motor)


def one_motor(motors: MotorParams, index: int) -> MotorParams:
    """The parameters of one motor as scalars (machine_models functions broadcast over them)."""
    return MotorParams(*(float(value[index]) for value in motors))


@dataclass(frozen=True)
class RLRequest:
    """The MeasureMotor service request for one motor (target_current_a, max_voltage_v)."""
    motor: str
    target_current_a: float
    max_voltage_v: float


def rl_request(machine: MachineConfig, motor: str, target_current_a: float | None = None,
               max_voltage_v: float | None = None) -> RLRequest:
    """A validated R/L measurement request; defaults from the motor's nominal model.

    Refused: a target current above the current limit (the driver trips OVER_CURRENT), a
    voltage above the supply, or a voltage that cannot drive the target current through the
    nominal R (the ramp would end NO_CURRENT)."""
    index = motor_index(machine, motor)
    nominal = one_motor(machine.motors, index)
    current = RL_CURRENT_FRACTION * nominal.current_limit_a if target_current_a is None else target_current_a
    needed = nominal.resistance_ohm * current if isinstance(current, (int, float)) else math.nan
    voltage = min(nominal.supply_voltage_v, RL_VOLTAGE_HEADROOM * needed) if max_voltage_v is None else max_voltage_v
    reasons = finite_positive("target_current_a", current) + finite_positive("max_voltage_v", voltage)
    if not reasons:
        if current > nominal.current_limit_a:
            reasons.append(f"target_current_a {current:g} A exceeds the current limit {nominal.current_limit_a:g} A")
        if voltage > nominal.supply_voltage_v:
            reasons.append(f"max_voltage_v {voltage:g} V exceeds the supply {nominal.supply_voltage_v:g} V")
        if voltage < needed:
            reasons.append(f"max_voltage_v {voltage:g} V cannot drive {current:g} A through the nominal "
                           f"{nominal.resistance_ohm:g} ohm (needs {needed:.3g} V)")
    refuse_if("R/L measurement", reasons)
    return RLRequest(motor, float(current), float(voltage))
