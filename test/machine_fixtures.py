"""Machines with hand-set trapezoid limits, for tests whose expected numbers are worked out from
those limits. The shipped configs derive their limits from the models (limits.source: models),
so their values move whenever a model parameter does."""
from machine_models.config import machine_from_parameters, machine_path, read_parameters_file

HAND_SET_LIMITS = {
    "corexy_printer": ([0.30, 0.30, 0.015, 0.08], [3.0, 3.0, 0.3, 10.0]),
    "cartesian_mill": ([0.04, 0.04, 0.02], [0.5, 0.5, 0.3]),
}


def hand_limits_parameters(name: str) -> dict:
    parameters = read_parameters_file(machine_path(name))
    velocity, accel = HAND_SET_LIMITS[name]
    parameters["machine.limits.source"] = "config"
    parameters["machine.limits.max_velocity_m_s"] = velocity
    parameters["machine.limits.max_accel_m_s2"] = accel
    return parameters


def hand_limits_machine(name: str):
    return machine_from_parameters(hand_limits_parameters(name), source=f"{name} (hand-set limits)")
