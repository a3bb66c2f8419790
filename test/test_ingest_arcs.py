"""Arc geometry: centres, senses, planes, helices, chordal tolerance, LinuxCNC's radius rule."""
import math

import numpy as np
import pytest
from test_ingest_support import MM, assert_contiguous, check, moves

from motion_planner.ingest.arcs import Arc, ArcError, centre_from_radius, check_radii
from motion_planner.ingest.codes import INCH_M, MM_M

TOLERANCE = 2e-6


def arc_points(batch):
    """Start point and every segment end of a batch (the arc's vertices)."""
    return np.vstack([batch.start[:1], batch.end])


def sagittas(points, centre, axes=(0, 1)):
    """Per chord: its arc's radius minus the distance from the centre to the chord's midpoint."""
    planar = points[:, list(axes)] - np.asarray(centre)
    radius = np.linalg.norm(planar, axis=1)
    middle = np.linalg.norm((planar[1:] + planar[:-1]) / 2, axis=1)
    return (radius[1:] + radius[:-1]) / 2 - middle


def test_quarter_circle_ijk_meets_the_tolerance_and_ends_exactly(tmp_path):
    batch = moves(tmp_path, "G1 X10 Y0 F600\nG3 X0 Y10 I-10 J0\n")
    arc = batch.slice(1)
    points = arc_points(arc)
    assert np.array_equal(arc.end[-1], [0.0, 10 * MM, 0.0, 0.0])
    assert np.allclose(np.linalg.norm(points[:, :2], axis=1), 10 * MM)
    errors = sagittas(points, (0, 0))
    assert errors.max() <= TOLERANCE * (1 + 1e-6)
    assert errors.max() > 0.5 * TOLERANCE, "no more segments than the tolerance needs"
    assert_contiguous(batch)


@pytest.mark.parametrize("code, through_positive_y", [("G3", True), ("G2", False)])
def test_g2_is_clockwise_and_g3_counter_clockwise_in_xy(tmp_path, code, through_positive_y):
    batch = moves(tmp_path, f"G1 X10 F600\n{code} X-10 I-10\n")
    y = batch.end[1:-1, 1]
    assert np.all(y > 0) if through_positive_y else np.all(y < 0)
    assert np.sum(batch.xyz_length()[1:]) == pytest.approx(math.pi * 10 * MM, rel=1e-4)


def test_r_form_short_and_long_arcs(tmp_path):
    short = moves(tmp_path, "G1 F600\nG2 X20 R10\n")
    long = moves(tmp_path, "G1 F600\nG2 X10 R-10\n")
    assert np.sum(short.xyz_length()) == pytest.approx(math.pi * 10 * MM, rel=1e-4)
    chord = 10 * MM
    short_angle = 2 * math.asin(chord / 2 / (10 * MM))
    assert np.sum(long.xyz_length()) == pytest.approx((2 * math.pi - short_angle) * 10 * MM, rel=1e-4)
    assert np.array_equal(long.end[-1], [10 * MM, 0, 0, 0])


def test_centre_from_radius_matches_linuxcnc_sides():
    assert centre_from_radius((0, 0), (2, 0), 1.0, clockwise=True) == pytest.approx((1, 0), abs=1e-12)
    assert centre_from_radius((0, 0), (1, 1), 1.0, clockwise=True) == pytest.approx((1, 0))
    assert centre_from_radius((0, 0), (1, 1), 1.0, clockwise=False) == pytest.approx((0, 1))
    assert centre_from_radius((0, 0), (1, 1), -1.0, clockwise=True) == pytest.approx((0, 1))
    with pytest.raises(ArcError, match="too small"):
        centre_from_radius((0, 0), (3, 0), 1.0, clockwise=True)


def test_full_circles_and_turns(tmp_path):
    one = moves(tmp_path, "G1 X10 F600\nG2 X10 Y0 I-10 J0\n", name="job.ngc")
    two = moves(tmp_path, "G1 X10 F600\nG2 X10 Y0 I-10 J0 P2\n", name="job.ngc")
    circle = 2 * math.pi * 10 * MM
    assert np.sum(one.xyz_length()[1:]) == pytest.approx(circle, rel=1e-4)
    assert np.sum(two.xyz_length()[1:]) == pytest.approx(2 * circle, rel=1e-4)
    assert np.array_equal(two.end[-1], one.end[-1])


def test_helix_rises_linearly_with_the_angle_and_e_follows(tmp_path):
    batch = moves(tmp_path, "M82\nG1 X10 F600\nG3 X10 Y0 Z4 I-10 J0 E2\n").slice(1)
    angle = np.unwrap(np.arctan2(batch.end[:, 1], batch.end[:, 0]))
    assert np.allclose(batch.end[:, 2], 4 * MM * angle / (2 * math.pi))
    assert np.allclose(batch.end[:, 3], 2 * MM * angle / (2 * math.pi))
    assert batch.end[-1].tolist() == [10 * MM, 0.0, 4 * MM, 2 * MM]


@pytest.mark.parametrize("plane, start, centre_words, end, normal, first_axis, second_axis", [
    ("G18", "Z10", "K-10", "X10 Z0", 1, 2, 0),   # ZX: from z towards x
    ("G19", "Y10", "J-10", "Y0 Z10", 0, 1, 2),   # YZ: from y towards z
])
def test_other_planes_turn_from_their_first_axis_to_their_second(
        tmp_path, plane, start, centre_words, end, normal, first_axis, second_axis):
    batch = moves(tmp_path, f"G1 {start} F600\n{plane} G3 {end} {centre_words}\n").slice(1)
    inner = batch.end[:-1]
    assert np.all(inner[:, first_axis] > 0) and np.all(inner[:, second_axis] > 0)
    assert np.all(batch.end[:, normal] == 0)
    radius = np.hypot(inner[:, first_axis], inner[:, second_axis])
    assert np.allclose(radius, 10 * MM)
    clockwise = moves(tmp_path, f"G1 {start} F600\n{plane} G2 {end} {centre_words}\n").slice(1)
    assert np.sum(clockwise.xyz_length()) == pytest.approx(3 * np.sum(batch.xyz_length()), rel=1e-4)


def test_tort_style_helix_in_g19_with_comment_between_words(tmp_path):
    text = "G21 F100\nG1 X28.586302 Y-18.293315 Z-8\n" \
           "G19 G3 F310 (270 345) J0.000000 K10.000000 X28.086302 Y-8.634057 Z-0.588190\n"
    batch = moves(tmp_path, text, name="job.ngc")
    assert np.allclose(batch.end[-1, :3] / MM, [28.086302, -8.634057, -0.588190])
    assert batch.feed[-1] == pytest.approx(310 * MM / 60)


def test_a_spiral_within_tolerance_ends_exactly_at_the_programmed_point(tmp_path):
    batch = moves(tmp_path, "G1 X10 F600\nG3 X-10.02 Y0 I-10 J0\n").slice(1)
    assert batch.end[-1].tolist() == [-10.02 * MM, 0.0, 0.0, 0.0]
    radius = np.linalg.norm(batch.end[:, :2], axis=1)
    assert np.all(np.diff(radius) >= -1e-15) and radius[0] > 10 * MM


@pytest.mark.parametrize("unit, r_start, r_end, ok", [
    (MM_M, 10.0, 10.02, True),       # under the absolute threshold 0.0283 mm
    (MM_M, 10.0, 10.05, False),      # over it and over 0.1 %
    (MM_M, 5000.0, 5001.0, True),    # over the absolute threshold but under 0.1 %
    (MM_M, 5000.0, 5003.0, False),   # over 100 times the absolute threshold
    (INCH_M, 1.0, 1.0025, True),     # inch threshold 0.00283 in
    (INCH_M, 1.0, 1.004, False),
])
def test_radius_mismatch_follows_linuxcnc(unit, r_start, r_end, ok):
    if ok:
        check_radii(r_start * unit, r_end * unit, unit)
    else:
        with pytest.raises(ArcError, match="differs"):
            check_radii(r_start * unit, r_end * unit, unit)


def test_zero_radius_is_refused():
    with pytest.raises(ArcError, match="zero-radius"):
        check_radii(0.0, 1e-3, MM_M)


def test_finer_tolerance_means_more_segments():
    arc = Arc((0.01, 0, 0, 0), (0.01, 0, 0, 0), 17, (0.0, 0.0), clockwise=True)
    coarse, fine = arc.segment_count(2e-6), arc.segment_count(2e-8)
    assert fine == pytest.approx(10 * coarse, rel=0.05)
    assert Arc((1, 0, 0, 0), (1, 0, 0, 0), 17, (0.0, 0.0), True).segment_count(1e-300) > 1e100


def test_an_arc_longer_than_a_batch_streams_contiguously(tmp_path):
    path = tmp_path / "job.gcode"
    path.write_text("G1 X100 F600\nG2 X100 Y0 I-100 J0\nG1 X0\n")
    from motion_planner import ingest
    batches = list(ingest.iter_moves(str(path), None, ingest.IngestOptions(batch_size=64)))
    assert all(len(b) == 64 for b in batches[:-1]) and len(batches) > 5
    whole = batches[0]
    for batch in batches[1:]:
        whole = whole.concatenate(batch)
    assert_contiguous(whole, start=[0, 0, 0, 0])
    assert whole.end[-2].tolist() == [0.1, 0.0, 0.0, 0.0] and whole.line[-1] == 3


def test_an_arc_needing_too_many_segments_is_refused(tmp_path):
    result = check(tmp_path, "G1 X100 F600\nG2 X100 Y0 I-100 J0 P100000\n", name="job.ngc")
    assert not result.ok and "segments" in result.errors[0].message


def test_absolute_arc_centres_with_g90_1(tmp_path):
    relative = moves(tmp_path, "G1 X20 Y10 F600\nG3 X10 Y20 I-10 J0\n", name="job.ngc")
    absolute = moves(tmp_path, "G1 X20 Y10 F600\nG90.1 G3 X10 Y20 I10 J10\n", name="job.ngc")
    assert np.array_equal(relative.end, absolute.end)
