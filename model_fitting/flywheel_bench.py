"""The flywheel bench of the motor test (seed 5.5.1) as a machine: one motor of a machine, on
the desk, turning a flywheel of known inertia.

The machine format needs x, y, z axes, so the bench is a cartesian machine at 1 rad per metre:
"axis" x is the motor's shaft angle, and its moving mass in kg is the flywheel's inertia in
kg m^2. Two more motors of the same make sit on y and z and stay disabled. The flywheel has no
friction of its own (bearing drag is the motor's, kd and Coulomb), so the bench's true axes are
its nominal ones; the motor keeps the machine's nominal and true parameters. The simulator
(MachineSimulator or sim_machine with the YAML file) then runs the flywheel test.
"""
from __future__ import annotations

import yaml

from machine_models.config import MachineConfig, machine_from_yaml
from model_fitting.characterisation import motor_index

SPARE_NAMES = ("bench_y", "bench_z")
WORKSPACE_M = 1e6          # a shaft angle is unbounded; the planner never sees this machine
MOTOR_KEYS = ("resistance_ohm", "inductance_h", "pole_pairs", "ke_v_s_per_rad", "kt_nm_per_a",
              "kd_nm_s_per_rad", "coulomb_friction_nm", "rotor_inertia_kg_m2", "supply_voltage_v",
              "current_limit_a")


def _motor_section(motors, index: int) -> dict:
    """The three bench motors' parameters: the chosen motor's, three times."""
    return {key: [float(getattr(motors, key)[index])] * 3 for key in MOTOR_KEYS}


def bench_parameters(machine: MachineConfig, motor: str, flywheel_inertia_kg_m2: float) -> dict:
    """The bench's machine parameters (nested, as under ros__parameters)."""
    if not flywheel_inertia_kg_m2 > 0:
        raise ValueError(f"flywheel inertia must be > 0 kg m^2, got {flywheel_inertia_kg_m2!r}")
    index = motor_index(machine, motor)
    spares = [name for name in SPARE_NAMES if name != motor]
    axes = {"moving_mass_kg": [float(flywheel_inertia_kg_m2), 0.0, 0.0],
            "coulomb_friction_n": [0.0] * 3, "viscous_friction_n_s_per_m": [0.0] * 3,
            "gravity_m_s2": [0.0] * 3}
    return {
        "name": f"{machine.name}_{motor}_flywheel",
        "kinematics": "cartesian",
        "axis_names": ["x", "y", "z"],
        "actuator_names": [motor, *spares[:2]],
        "rads_per_m": [1.0, 1.0, 1.0],
        "workspace_min_m": [-WORKSPACE_M] * 3,
        "workspace_max_m": [WORKSPACE_M] * 3,
        "start_position_m": [0.0] * 3,
        "limits": {"source": "config", "max_velocity_m_s": [1000.0] * 3, "max_accel_m_s2": [1e5] * 3,
                   "actuator_max_velocity_rad_s": [0.0] * 3, "actuator_max_accel_rad_s2": [0.0] * 3,
                   "rapid_velocity_m_s": 1000.0, "junction_deviation_m": 0.0,
                   "square_corner_velocity_m_s": 0.0, "blend_tolerance_m": 1e-5,
                   "optimizer_horizon_m": 0.3},
        "motors": _motor_section(machine.motors, index),
        "true_motors": _motor_section(machine.true_motors, index),
        "axes": axes,
        "true_axes": dict(axes),
    }


def bench_yaml(machine: MachineConfig, motor: str, flywheel_inertia_kg_m2: float) -> str:
    """The bench as a machine YAML file's text (ros__parameters form, for sim_machine --machine)."""
    tree = bench_parameters(machine, motor, flywheel_inertia_kg_m2)
    header = (f"# Flywheel bench of motor {motor} of {machine.name}: x is the shaft (1 rad/m),\n"
              f"# its moving mass the flywheel inertia {flywheel_inertia_kg_m2:g} kg m^2.\n")
    return header + yaml.safe_dump({"/**": {"ros__parameters": {"machine": tree}}}, sort_keys=False)


def flywheel_bench(machine: MachineConfig, motor: str, flywheel_inertia_kg_m2: float) -> MachineConfig:
    """The bench as a validated MachineConfig."""
    return machine_from_yaml(bench_yaml(machine, motor, flywheel_inertia_kg_m2),
                             source=f"<flywheel bench of {machine.name}>")
