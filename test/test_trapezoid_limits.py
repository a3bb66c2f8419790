"""Limits along a direction: per-axis limits scale with the direction's components, actuator
limits map through the kinematics (on CoreXY a diagonal drives one motor only)."""
import math

import numpy as np
import pytest

from machine_fixtures import hand_limits_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.trapezoid import PlannerSettings, plan_moves, sample_blocks
from motion_planner.trapezoid.limits import DirectionLimits, component_limit, replace_limits

RAD_PER_M = 196.349540849     # |rads_per_m| of corexy_printer's belts
MOTOR_MAX = 110.0             # rad/s, a and b


@pytest.fixture(scope="module")
def corexy():
    return hand_limits_machine("corexy_printer")


def test_component_limit_is_grbls_limit_value_by_axis_maximum():
    unit = np.array([[1.0, 0.0], [0.6, -0.8], [0.0, 0.0], [0.0, 1.0]])
    maximum = np.array([3.0, 0.0])  # the second component unlimited
    np.testing.assert_array_equal(component_limit(maximum, unit), [3.0, 5.0, np.inf, np.inf])


def test_corexy_diagonal_is_bound_by_one_motor(corexy):
    limits = DirectionLimits(corexy)
    half = math.sqrt(0.5)
    speed, _ = limits.speed_and_accel(np.array([[half, half, 0, 0], [half, -half, 0, 0], [1.0, 0, 0, 0]]))
    # diagonals: one motor turns at sqrt(2) * r per metre; along x both turn at r (axis 0.3 binds)
    one_motor = MOTOR_MAX / (math.sqrt(2.0) * RAD_PER_M)
    np.testing.assert_allclose(speed, [one_motor, one_motor, 0.30], rtol=1e-12)
    assert one_motor < 0.30 / half  # the motor, not the axes, limits the diagonal


def test_corexy_diagonal_rapid_drives_only_motor_b_at_its_limit(corexy):
    machine = replace_limits(corexy, rapid_velocity_m_s=1.0, max_velocity_m_s=np.array([1.0, 1.0, 0.015, 0.08]))
    batch = MoveBatch.from_arrays([[0.0, 0.0, 0.0, 0.0]], [[0.15, 0.15, 0.0, 0.0]], [np.inf], rapid=[True])
    blocks = plan_moves(machine, [batch])
    chunks = list(sample_blocks(machine, blocks, 0.001))
    velocity = np.concatenate([c.velocities for c in chunks])
    assert np.abs(velocity[:, 0]).max() < 1e-12                       # motor a stands still
    assert np.abs(velocity[:, 1]).max() == pytest.approx(MOTOR_MAX, rel=1e-12)


def test_actuator_acceleration_limit_maps_the_same_way(corexy):
    machine = replace_limits(corexy, actuator_max_accel_rad_s2=np.array([400.0, 400.0, 0.0, 0.0]))
    half = math.sqrt(0.5)
    accel = DirectionLimits(machine).accel(np.array([[half, half, 0, 0], [1.0, 0, 0, 0]]))
    np.testing.assert_allclose(accel, [400.0 / (math.sqrt(2.0) * RAD_PER_M), min(3.0, 400.0 / RAD_PER_M)],
                               rtol=1e-12)


def test_path_acceleration_cap_and_rapid_rate(corexy):
    batch = MoveBatch.from_arrays([[0.0, 0.0, 0.0, 0.0]], [[0.1, 0.0, 0.0, 0.0]], [np.inf], rapid=[True])
    machine = replace_limits(corexy, rapid_velocity_m_s=0.2)
    blocks = plan_moves(machine, [batch], PlannerSettings(path_accel_m_s2=1.5))
    assert blocks.v_peak[0] == 0.2 and blocks.accel[0] == 1.5
    assert blocks.duration[0] == pytest.approx(0.1 / 0.2 + 0.2 / 1.5, rel=1e-12)
