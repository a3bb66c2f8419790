"""Closed-form times and positions of every profile case: accelerate-cruise-decelerate,
triangle, accelerate-only, decelerate-only, cruise-only."""
import math

import numpy as np
import pytest

from machine_fixtures import hand_limits_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.trapezoid import plan_moves
from motion_planner.trapezoid.limits import replace_limits

ACCEL = 3.0   # x axis acceleration of the test machine, m/s^2
FEED = 0.1


@pytest.fixture(scope="module")
def machine():
    return replace_limits(hand_limits_machine("corexy_printer"), actuator_max_velocity_rad_s=np.zeros(4))


def along_x(lengths, feed=FEED):
    """Collinear moves along x (straight junctions pass at the feed)."""
    x = np.concatenate([[0.0], np.cumsum(lengths)])
    points = np.zeros((len(x), 4))
    points[:, 0] = x
    return MoveBatch.from_arrays(points[:-1], points[1:], np.full(len(lengths), feed))


def test_accelerate_cruise_decelerate(machine):
    length = 0.05
    blocks = plan_moves(machine, [along_x([length])])
    assert blocks.duration[0] == pytest.approx(length / FEED + FEED / ACCEL, rel=1e-12)
    assert blocks.t_accel[0] == pytest.approx(FEED / ACCEL, rel=1e-12)
    assert blocks.t_cruise[0] == pytest.approx(length / FEED - FEED / ACCEL, rel=1e-12)


def test_triangle(machine):
    length = 0.002  # < FEED^2 / ACCEL: never reaches the feed
    blocks = plan_moves(machine, [along_x([length])])
    assert blocks.duration[0] == pytest.approx(2.0 * math.sqrt(length / ACCEL), rel=1e-12)
    assert blocks.t_cruise[0] == 0.0
    assert blocks.v_peak[0] == pytest.approx(math.sqrt(ACCEL * length), rel=1e-12)


def test_accelerate_only_then_cruise_only_then_decelerate_only(machine):
    """A short move that cannot reach the feed before a straight junction accelerates all the
    way; a move between two at the feed cruises; the mirror image decelerates all the way."""
    short = 0.001
    lengths = [short, 0.05, 0.02, 0.05, short]
    blocks = plan_moves(machine, [along_x(lengths)])
    ramp_speed = math.sqrt(2.0 * ACCEL * short)
    assert blocks.v_exit[0] == pytest.approx(ramp_speed, rel=1e-12)
    assert blocks.duration[0] == pytest.approx(math.sqrt(2.0 * short / ACCEL), rel=1e-12)
    assert blocks.t_cruise[0] == 0.0 and blocks.t_decel[0] == 0.0
    assert blocks.duration[2] == pytest.approx(0.02 / FEED, rel=1e-12)
    assert blocks.t_accel[2] == 0.0 and blocks.t_decel[2] == 0.0
    assert blocks.duration[4] == pytest.approx(math.sqrt(2.0 * short / ACCEL), rel=1e-12)
    assert blocks.t_accel[4] == 0.0 and blocks.t_cruise[4] == 0.0
    middle = (0.05 - (FEED ** 2 - ramp_speed ** 2) / (2 * ACCEL)) / FEED + (FEED - ramp_speed) / ACCEL
    assert blocks.duration[1] == pytest.approx(middle, rel=1e-12)


def test_positions_follow_the_closed_form_in_every_phase(machine):
    length = 0.05
    blocks = plan_moves(machine, [along_x([length])])
    t_a, t_c = blocks.t_accel[0], blocks.t_cruise[0]
    end = blocks.duration[0]
    tau = np.array([0.0, 0.5 * t_a, t_a, t_a + 0.5 * t_c, t_a + t_c + 0.5 * t_a, end, end + 1.0])
    s, v, a, _ = blocks.evaluate(np.zeros(len(tau), int), tau)
    ramp = 0.5 * ACCEL * t_a ** 2
    expected_s = [0.0, 0.5 * ACCEL * (0.5 * t_a) ** 2, ramp, ramp + FEED * 0.5 * t_c,
                  length - 0.5 * ACCEL * (0.5 * t_a) ** 2, length, length]
    np.testing.assert_allclose(s, expected_s, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v, [0.0, 0.5 * FEED, FEED, FEED, 0.5 * FEED, 0.0, 0.0], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(a, [ACCEL, ACCEL, 0.0, 0.0, -ACCEL, 0.0, 0.0])


def test_e_only_move_length_is_its_filament_travel(machine):
    """A retract moves e only: its length is |de| and the e axis limits (10 m/s^2) apply."""
    de = 0.001
    batch = MoveBatch.from_arrays([[0.0, 0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0, -de]], [0.04])
    blocks = plan_moves(machine, [batch])
    assert blocks.length[0] == de
    np.testing.assert_array_equal(blocks.unit[0], [0.0, 0.0, 0.0, -1.0])
    assert blocks.duration[0] == pytest.approx(de / 0.04 + 0.04 / 10.0, rel=1e-12)


def test_e_rides_along_and_limits_a_fast_extruding_move(machine):
    """e moves in proportion to xyz; when its share is large the e limits cap the path."""
    batch = MoveBatch.from_arrays([[0.0, 0.0, 0.0, 0.0]], [[0.01, 0.0, 0.0, 0.02]], [0.3])
    blocks = plan_moves(machine, [batch])
    assert blocks.length[0] == 0.01 and blocks.unit[0, 3] == 2.0
    assert blocks.v_peak[0] == pytest.approx(0.08 / 2.0, rel=1e-12)  # e max 0.08 m/s
    assert blocks.accel[0] == pytest.approx(3.0, rel=1e-12)           # x (3) binds before e (10 / 2)
