"""The setpoint judge: currents required by sampled setpoints, against what the drivers deliver."""
import numpy as np
import pytest

from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine, required_currents
from machine_models.motor import dq_current_bounds
from motion_planner.setpoint_judge import judge_setpoints

INTERVAL = 0.001


@pytest.fixture(scope="module")
def mill():
    machine = load_machine("cartesian_mill")
    return machine, plant_from_machine(machine)


def test_constant_acceleration_is_judged_as_the_model_says(mill):
    machine, plant = mill
    accel = 0.4
    t = np.arange(0.0, 0.1, INTERVAL)
    axis = np.zeros((len(t), 3))
    axis[:, 0] = 0.5 * accel * t ** 2
    positions = axis @ np.asarray(machine.kinematic_params.matrix, float).T
    judged = judge_setpoints(plant, positions, INTERVAL)
    velocity = np.zeros((len(t), 3))
    velocity[:, 0] = accel * t
    required = np.asarray(required_currents(plant, velocity, np.tile([accel, 0.0, 0.0], (len(t), 1))))[1:-1]
    rotor = velocity @ np.asarray(machine.kinematic_params.matrix, float).T
    _, upper = dq_current_bounds(plant.motors, rotor[1:-1])
    np.testing.assert_allclose(judged.current_use[:, 0], required[:, 0] / np.asarray(upper)[:, 0], rtol=2e-3)
    assert judged.peak_current_use == pytest.approx(float(np.max(judged.current_use)))
    assert judged.worst_actuator == 0 or judged.peak_current_use == float(judged.current_use[:, 2].max())
    # accelerating steadily the current rises only through friction and back-EMF: far from the rate limit
    assert 0.0 <= judged.peak_didt_use < 0.05


def test_a_jump_in_the_setpoints_is_far_beyond_the_limits(mill):
    machine, plant = mill
    positions = np.zeros((20, 3))
    positions[10:, 0] = 0.5                      # half a radian within one millisecond
    judged = judge_setpoints(plant, positions, INTERVAL)
    assert judged.peak_current_use > 10.0 and judged.worst_actuator == 0


def test_bad_setpoints_are_refused_by_name(mill):
    _, plant = mill
    with pytest.raises(ValueError, match="actuators"):
        judge_setpoints(plant, np.zeros((10, 4)), INTERVAL)
    with pytest.raises(ValueError, match="interval_s"):
        judge_setpoints(plant, np.zeros((10, 3)), 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        judge_setpoints(plant, np.full((10, 3), np.nan), INTERVAL)
