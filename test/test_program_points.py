"""A program's own job control, without ROS: M220 parsed into the check summary (located errors
beyond 0-200 %), pause points and M220 factors cutting the trajectory chunks
(motion_planner.program_points, job_stream.chunks)."""
import numpy as np
import pytest

from machine_models.config import load_machine
from motion_planner import ingest
from motion_planner.ingest.check import as_text
from motion_planner.job_stream import chunks
from motion_planner.program_points import ProgramPoints

PRINTER = load_machine("corexy_printer")

PROGRAM = """G90
G1 X20 Y20 F3000
M220 S50
G1 X30 Y20
G1 X30 Y30
M600
G1 X40 Y30
M1
G1 X40 Y40
M220 B
M220 S150
G1 X50 Y40
M220 R
G1 X50 Y50
M0
G1 X60 Y50
"""


@pytest.fixture
def job(tmp_path):
    path = tmp_path / "part.gcode"
    path.write_text(PROGRAM)
    return str(path)


def test_m220_and_the_pause_points_are_in_the_check_summary(job):
    result = ingest.validate_job(job, PRINTER)
    assert result.ok, result.errors
    assert result.feed_overrides == [{"line": 3, "factor": 0.5}, {"line": 11, "factor": 1.5},
                                     {"line": 13, "factor": 0.5}]
    assert [p["code"] for p in result.pauses] == ["M600", "M1", "M0"]
    assert result.to_json_dict()["feed_overrides"][0] == {"line": 3, "factor": 0.5}
    text = as_text(result)
    assert "pauses at line 6 (M600), 8 (M1), 15 (M0)" in text
    assert "feed override (M220) at line 3 (50%), 11 (150%), 13 (50%)" in text


@pytest.mark.parametrize("text, message", [("M220 S250", "0 to 200 percent"), ("M220 S-5", "0 to 200 percent"),
                                           ("M220 Q7", "S<percent>, B or R")])
def test_m220_out_of_range_is_a_located_error(tmp_path, text, message):
    path = tmp_path / "bad.gcode"
    path.write_text(f"G1 X10 Y10 F600\n{text}\nG1 X20 Y10\n")
    result = ingest.validate_job(str(path), PRINTER)
    assert not result.ok and result.errors[0].line == 2 and message in result.errors[0].message


def _chunks(job, optional_stop, size=200):
    result = ingest.validate_job(job, PRINTER)
    points = ProgramPoints.from_check(result.pauses, result.feed_overrides, "part.gcode", optional_stop)
    return list(chunks(ingest.iter_moves(job, PRINTER), size, points))


@pytest.mark.parametrize("size", [1, 2, 200])
def test_chunks_end_at_the_pause_points_and_start_at_the_feed_overrides(job, size):
    out = _chunks(job, optional_stop=True, size=size)
    moves = np.concatenate([c.moves.line for c in out])
    reference = np.concatenate([b.line for b in ingest.iter_moves(job, PRINTER)])
    assert np.array_equal(moves, reference), "every move once, in order"
    pauses = [(c.pause.reason, c.moves.line[-1]) for c in out if c.pause]
    assert pauses == [("M600 filament change at part.gcode:6", 6), ("M1 optional stop at part.gcode:8", 8),
                      ("M0 program pause at part.gcode:15", 15)]
    for c in out:
        if c.pause:   # it ends with the pause point's stop row
            assert np.all(c.moves.end[-1] == c.moves.start[-1])
    overrides = [(c.feed_override, c.moves.line[0]) for c in out if c.feed_override is not None]
    assert overrides == [(0.5, 4), (1.5, 12), (0.5, 14)]
    assert [c.sequence for c in out] == list(range(len(out))) and out[-1].end_of_job
    assert sum(c.end_of_job for c in out) == 1


def test_the_optional_stop_switch_off_makes_m1_no_pause(job):
    out = _chunks(job, optional_stop=False)
    assert [c.pause.code for c in out if c.pause] == ["M600", "M0"]


def test_a_job_without_points_chunks_as_before(job):
    plain = list(chunks(ingest.iter_moves(job, PRINTER), 200))
    assert len(plain) == 1 and plain[0].pause is None and plain[0].feed_override is None
