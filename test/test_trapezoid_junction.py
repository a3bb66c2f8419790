"""Corner speeds: GRBL junction deviation with per-axis junction acceleration, Klipper's square
corner velocity, straight and reversed junctions, stops, and the e axis in the angle."""
import math

import numpy as np
import pytest

from machine_fixtures import hand_limits_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.trapezoid import PlannerSettings, plan_moves
from motion_planner.trapezoid.limits import replace_limits

FAST = 0.5       # m/s: above every junction speed tested, below sqrt(2 a LONG)
LONG = 0.1       # m: long enough that no move limits its neighbours' corner speed


def machine_with(accel=(3.0, 3.0, 0.3, 10.0), deviation=5e-5, scv=0.0):
    base = hand_limits_machine("corexy_printer")
    return replace_limits(base, max_velocity_m_s=np.array([5.0, 5.0, 5.0, 5.0]),
                          max_accel_m_s2=np.array(accel, float),
                          actuator_max_velocity_rad_s=np.zeros(4), actuator_max_accel_rad_s2=np.zeros(4),
                          rapid_velocity_m_s=5.0, junction_deviation_m=deviation,
                          square_corner_velocity_m_s=scv)


def corner(change_deg, length=LONG):
    """Two moves in the xy plane turning by change_deg (0: straight on), from rest to rest."""
    turn = math.radians(change_deg)
    points = np.array([[0.0, 0.0, 0.0, 0.0], [length, 0.0, 0.0, 0.0],
                       [length * (1 + math.cos(turn)), length * math.sin(turn), 0.0, 0.0]])
    return MoveBatch.from_arrays(points[:-1], points[1:], [FAST, FAST])


def junction_speed(machine, batch, settings=None):
    blocks = plan_moves(machine, [batch], settings)
    assert blocks.v_exit[0] == pytest.approx(blocks.v_entry[1], abs=0.0)
    return blocks.v_exit[0]


def grbl_speed(change_deg, accel_xy, deviation):
    """GRBL: theta between the reversed incoming and the outgoing direction; the junction
    acceleration is limit_value_by_axis_maximum on the unit vector of (out - in)."""
    turn = math.radians(change_deg)
    come, go = np.array([1.0, 0.0]), np.array([math.cos(turn), math.sin(turn)])
    theta = math.pi - turn
    change = (go - come) / np.linalg.norm(go - come)
    accel = min(a / abs(c) for a, c in zip(accel_xy, change) if c != 0.0)
    sin_half = math.sin(theta / 2)
    return math.sqrt(accel * deviation * sin_half / (1.0 - sin_half))


@pytest.mark.parametrize("change_deg", [10.0, 45.0, 90.0, 135.0, 170.0])
@pytest.mark.parametrize("accel_xy", [(3.0, 3.0), (1.0, 4.0)])
def test_junction_speed_matches_grbl_formula(change_deg, accel_xy):
    machine = machine_with(accel=(*accel_xy, 0.3, 10.0))
    expected = grbl_speed(change_deg, accel_xy, 5e-5)
    assert junction_speed(machine, corner(change_deg)) == pytest.approx(expected, rel=1e-12)


def test_junction_acceleration_is_limited_along_the_velocity_change():
    """x slow, y fast: a corner whose velocity change is mostly along x is taken slower."""
    machine = machine_with(accel=(1.0, 8.0, 0.3, 10.0))
    shallow = junction_speed(machine, corner(30.0))   # change vector mostly along y
    expected = grbl_speed(30.0, (1.0, 8.0), 5e-5)
    assert shallow == pytest.approx(expected, rel=1e-12)
    turned = MoveBatch.from_arrays([[0, 0, 0, 0], [0, LONG, 0, 0]],
                                   [[0, LONG, 0, 0], [LONG * math.sin(math.radians(30)),
                                                      LONG * (1 + math.cos(math.radians(30))), 0, 0]],
                                   [FAST, FAST])
    assert junction_speed(machine, turned) < shallow


def test_square_corner_velocity_takes_a_right_angle_at_that_speed():
    machine = machine_with(scv=0.005)
    assert junction_speed(machine, corner(90.0)) == pytest.approx(0.005, rel=1e-12)
    # Klipper: d = scv^2 (sqrt(2) - 1) / a, the same junction formula at other angles
    accel = 3.0 / math.cos(math.radians(22.5))  # along the 45 degree change of a 45 degree turn
    deviation = 0.005 ** 2 * (math.sqrt(2.0) - 1.0) / accel
    sin_half = math.sin(math.radians(135.0) / 2)
    expected = math.sqrt(accel * deviation * sin_half / (1.0 - sin_half))
    assert junction_speed(machine, corner(45.0)) == pytest.approx(expected, rel=1e-12)


def test_square_corner_velocity_circle_touches_short_moves_no_further_than_midway():
    """Klipper's centripetal limit v^2 <= a * L/2 * tan(theta/2) on short moves."""
    machine = machine_with(scv=0.05)
    length = 2e-4
    speed = junction_speed(machine, corner(90.0, length=length))
    accel = 3.0  # each move is along one axis
    assert speed == pytest.approx(math.sqrt(accel * 0.5 * length * math.tan(math.radians(45.0))), rel=1e-12)


def test_junction_deviation_setting_overrides_the_machine():
    machine = machine_with(deviation=5e-5)
    settings = PlannerSettings(junction_deviation_m=2e-4)
    assert junction_speed(machine, corner(90.0), settings) == pytest.approx(
        grbl_speed(90.0, (3.0, 3.0), 2e-4), rel=1e-12)


def test_straight_junction_keeps_the_feed_and_reversal_stops():
    machine = machine_with()
    straight = MoveBatch.from_arrays([[0, 0, 0, 0], [LONG, 0, 0, 0]], [[LONG, 0, 0, 0], [2 * LONG, 0, 0, 0]],
                                     [0.05, 0.08])
    assert junction_speed(machine, straight) == pytest.approx(0.05, rel=1e-12)  # the slower feed
    assert junction_speed(machine, corner(180.0)) == 0.0


def test_angle_thresholds_pass_or_stop_near_straight_and_near_reversal():
    machine = machine_with()
    settings = PlannerSettings(straight_below_deg=18.0, reversal_above_deg=162.0)
    assert junction_speed(machine, corner(17.0), settings) == pytest.approx(FAST)
    assert junction_speed(machine, corner(19.0), settings) == pytest.approx(
        grbl_speed(19.0, (3.0, 3.0), 5e-5), rel=1e-12)
    assert junction_speed(machine, corner(163.0), settings) == 0.0


def test_e_only_move_joins_at_rest_when_the_angle_is_xyz_only():
    machine = machine_with()
    points = np.array([[0, 0, 0, 0], [LONG, 0, 0, 0.004], [LONG, 0, 0, 0.003]], float)
    batch = MoveBatch.from_arrays(points[:-1], points[1:], [0.05, 0.03])
    assert junction_speed(machine, batch, PlannerSettings(junction_with_e=False)) == 0.0
    with_e = junction_speed(machine, batch, PlannerSettings(junction_with_e=True))
    assert 0.0 < with_e <= 0.03


def test_where_the_extrusion_per_mm_steps_the_extruder_velocity_steps_by_one_interval_of_its_accel_at_most():
    """A travel straight into a priming move (18 mm of filament over 1.6 mm, as triangle.gcode's
    first): straight on in xyz, so junction deviation alone keeps the feed, and the extruder's
    speed would step from 0 to 11 x the path speed within one sample (Klipper caps the step by
    its extruder's instantaneous_corner_velocity)."""
    machine = machine_with()
    points = np.array([[0, 0, 0, 0], [LONG, 0, 0, 0], [LONG + 0.0016, 0, 0, 0.018]], float)
    batch = MoveBatch.from_arrays(points[:-1], points[1:], [FAST, FAST])
    interval = 0.001
    capped = junction_speed(machine, batch, PlannerSettings(setpoint_interval_s=interval))
    e_step = 10.0 * interval                              # the e axis's accel limit over one interval
    assert capped == pytest.approx(e_step / (0.018 / 0.0016), rel=1e-9)
    assert junction_speed(machine, batch, PlannerSettings()) > 10 * capped   # no cap: the feed, nearly
    # xyz corners are junction deviation's alone: the cap is for the axes beyond xyz
    assert junction_speed(machine, corner(90.0), PlannerSettings(setpoint_interval_s=interval)) == pytest.approx(
        junction_speed(machine, corner(90.0)), rel=1e-12)


@pytest.mark.parametrize("kind", ["dwell", "zero_length"])
def test_dwell_and_zero_length_moves_force_rest(kind):
    machine = machine_with()
    points = np.array([[0, 0, 0, 0], [LONG, 0, 0, 0], [LONG, 0, 0, 0], [2 * LONG, 0, 0, 0]], float)
    dwell = [0.0, 0.5 if kind == "dwell" else 0.0, 0.0]
    blocks = plan_moves(machine, [MoveBatch.from_arrays(points[:-1], points[1:], [0.05] * 3, dwell=dwell)])
    assert blocks.v_exit[0] == 0.0 and blocks.v_entry[2] == 0.0
    assert blocks.duration[1] == dwell[1]
