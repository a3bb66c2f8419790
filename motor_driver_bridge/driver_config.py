"""The CONFIGURE a bridge sends: one driver's settings from the machine's nominal model.

Current PI (kp = wc L, ki = wc R: the zero cancels the winding's pole; the seed's section 5.4
swaps the two), position PID by pole placement on the inertia the actuator feels, the motor's
current limit and supply, the host's timing (setpoint and telemetry intervals, watchdog), and
the current loop's control flags (the decoupling feedforward, on unless the tuning turns it off).
ROS-free: the driver_bridge node and the tests build the same message.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from machine_models.config import MachineConfig
from machine_models.loop_tuning import actuator_inertia, current_loop_gains, position_loop_gains
from motor_driver_bridge.protocol import SUPPLY_MAX_FRACTION, SUPPLY_MIN_FRACTION, Configure, ControlFlag, LoopMode


@dataclass(frozen=True)
class DriverTuning:
    """What the host chooses; the rest comes from the machine's nominal motor model."""
    current_bandwidth_hz: float = 1000.0
    position_bandwidth_hz: float = 40.0
    setpoint_interval_us: int = 1000
    telemetry_interval_us: int = 1000
    telemetry_batch: int = 10
    watchdog_timeout_ms: int = 250
    hold_time_ms: int = 500
    decoupling: bool = True    # the current PI's d-q decoupling and back-EMF feedforward (protocol 1.1)


def halt_deceleration(machine: MachineConfig) -> np.ndarray:
    """rad/s^2: the largest actuator acceleration the axis limits allow (HALT stops at it)."""
    matrix = np.abs(np.asarray(machine.kinematic_params.matrix, dtype=float))
    return matrix @ np.asarray(machine.limits.max_accel_m_s2, dtype=float)


def control_flags(machine: MachineConfig, actuator: str, tuning: DriverTuning) -> int:
    """NO_DECOUPLING unless the tuning wants the decoupling; BRAKE where the machine has one;
    HOLD_ON_FAULT on a gravity-loaded actuator without a brake (protocol 1.2): its driver must
    never let go by itself (with a brake it may: the brake holds once it is disabled);
    FAULT_LINE where the machine wires the driver to its fault line (protocol 1.4)."""
    flags = 0 if tuning.decoupling else int(ControlFlag.NO_DECOUPLING)
    if actuator in machine.fault_line:
        flags |= int(ControlFlag.FAULT_LINE)
    if actuator in machine.brakes:
        flags |= int(ControlFlag.BRAKE)
    elif actuator in machine.gravity_loaded:
        flags |= int(ControlFlag.HOLD_ON_FAULT)
    return flags


def configure_for(machine: MachineConfig, actuator: str, tuning: DriverTuning = DriverTuning()) -> Configure:
    """The CONFIGURE of one actuator's driver; ValueError for an unknown actuator."""
    if actuator not in machine.actuator_names:
        raise ValueError(f"no actuator {actuator!r} in {machine.name} "
                         f"(actuators: {', '.join(machine.actuator_names)})")
    k = machine.actuator_names.index(actuator)
    motor = type(machine.motors)(*(np.asarray(field, dtype=float)[k] for field in machine.motors))
    current_kp, current_ki = (float(g) for g in current_loop_gains(motor, tuning.current_bandwidth_hz))
    inertia = float(actuator_inertia(machine.kinematic_params.matrix, machine.axes.moving_mass_kg,
                                     machine.motors.rotor_inertia_kg_m2)[k])
    gains = position_loop_gains(inertia, float(motor.kt_nm_per_a), tuning.position_bandwidth_hz)
    supply = float(motor.supply_voltage_v)
    config = Configure(
        resistance_ohm=float(motor.resistance_ohm), inductance_h=float(motor.inductance_h),
        current_bandwidth_hz=tuning.current_bandwidth_hz, current_kp=current_kp, current_ki=current_ki,
        **{name: float(gain) for name, gain in gains.items()},
        current_limit_a=float(motor.current_limit_a), supply_nominal_v=supply,
        supply_min_v=SUPPLY_MIN_FRACTION * supply, supply_max_v=SUPPLY_MAX_FRACTION * supply,
        halt_decel_rad_s2=max(float(halt_deceleration(machine)[k]), 1.0),
        setpoint_interval_us=tuning.setpoint_interval_us, telemetry_interval_us=tuning.telemetry_interval_us,
        watchdog_timeout_ms=tuning.watchdog_timeout_ms, hold_time_ms=tuning.hold_time_ms,
        loop_mode=LoopMode.POSITION, telemetry_batch=tuning.telemetry_batch,
        control_flags=control_flags(machine, actuator, tuning))
    problem = config.problem()
    if problem is not None:
        raise ValueError(f"driver {actuator}: CONFIGURE.{problem} = {getattr(config, problem)!r} is invalid")
    return config
