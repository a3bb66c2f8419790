"""Real G-code: the shared files (LinuxCNC, BambuStudio, Klipper), pyGCodeDecode's slicer files
and the built-in demo part; both passes agree, the fast path agrees with the general one."""
import numpy as np
import pytest
from test_ingest_support import (PYGCD_DATA, REPO, SHARED, assert_contiguous, assert_errors_located,
                                 concatenate, machine)

from motion_planner import ingest
from motion_planner.ingest import gcode

needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"no shared G-code at {SHARED}")
START = ingest.IngestOptions(homing="start")


def validate(path, machine=None, options=None):
    result = ingest.validate_job(str(path), machine, options)
    assert_errors_located(result, path)
    return result


@needs_shared
@pytest.mark.parametrize("name, word", [("bad-no-feed-rate.ngc", "g1"), ("bad-no-ijr.ngc", "g2")])
def test_linuxcnc_bad_files_are_rejected(name, word):
    result = validate(SHARED / "linuxcnc" / name)
    assert not result.ok and [(e.line, e.column, e.word) for e in result.errors] == [(2, 1, word)]
    with pytest.raises(ingest.JobError):
        list(ingest.iter_moves(str(SHARED / "linuxcnc" / name)))


@needs_shared
@pytest.mark.parametrize("name, mill, moves_at_least", [
    ("arcspiral.ngc", True, 4000), ("tort.ngc", True, 9000), ("cds.ngc", False, 1000)])
def test_linuxcnc_programs_parse(name, mill, moves_at_least):
    path = SHARED / "linuxcnc" / name
    result = validate(path, machine("cartesian_mill") if mill else None)
    assert result.ok, [str(e) for e in result.errors]
    assert result.move_count >= moves_at_least


@needs_shared
def test_arcspiral_is_in_inches_and_ends_where_linuxcnc_ends_it():
    result = validate(SHARED / "linuxcnc" / "arcspiral.ngc")
    assert result.end_position_m == pytest.approx([0.001990 * 0.0254, 0.000200 * 0.0254, 0.0254])
    assert result.skipped == {"M3": 1, "S": 1} and result.ignored == {"G64": 1}


@needs_shared
def test_cds_leaves_the_mill_volume_by_a_located_error():
    result = validate(SHARED / "linuxcnc" / "cds.ngc", machine("cartesian_mill"))
    assert not result.ok and all("outside the work volume" in e.message for e in result.errors)


@needs_shared
def test_bambustudio_print_needs_homing_to_start():
    path = SHARED / "printer" / "bambustudio-square-ring.gcode"
    refused = validate(path, machine("corexy_printer"))
    assert [(e.line, e.word) for e in refused.errors] == [(371, "G28"), (1017, "G28")]
    result = validate(path, machine("corexy_printer"), START)
    assert result.ok and result.ignored["M204"] == 3 and result.skipped["M73"] == 64


@needs_shared
def test_klipper_test_file_is_rejected_for_its_extended_command():
    result = validate(SHARED / "printer" / "klipper-test-move.gcode", None, START)
    assert [(e.line, e.column, e.word) for e in result.errors] == [(30, 1, "GET_POSITION")]


@pytest.mark.parametrize("name, options", [
    ("triangle.gcode", None), ("bee.gcode", None), ("cubhelix.gcode", START), ("benchy.gcode", START)])
def test_slicer_files_parse_and_both_passes_agree(name, options):
    path = str(PYGCD_DATA / name)
    result = validate(path, None, options)
    assert result.ok, [str(e) for e in result.errors]
    batches = list(ingest.iter_moves(path, None, options))
    assert all(len(b) <= 4096 for b in batches)
    whole = concatenate(batches)
    assert_contiguous(whole, start=[0, 0, 0, 0])
    assert len(whole) == result.move_count
    assert np.sum(whole.xyz_length()) == pytest.approx(result.path_length_m, rel=1e-12)
    assert whole.end[-1, :3].tolist() == result.end_position_m


def test_benchy_summary():
    result = validate(PYGCD_DATA / "benchy.gcode", None, START)
    assert result.line_count == 232142 and result.ignored["M204"] == 9157
    assert result.bounds_m[0][1] == pytest.approx(-0.002), "the purge line at Y-2"


def test_brace_is_rejected_at_its_tool_change_parameters(tmp_path):
    path = tmp_path / "brace-head.gcode"
    path.write_text("".join((PYGCD_DATA / "brace.gcode").read_text().splitlines(keepends=True)[:40]))
    result = validate(path, None, START)
    assert [(e.line, e.column, e.word) for e in result.errors] == [(16, 4, "R")]


def test_demo_part_is_valid_on_the_printer():
    result = validate(REPO / "motion_planner" / "data" / "demo_part.gcode", machine("corexy_printer"))
    assert result.ok and result.move_count > 100


def test_fast_path_agrees_with_the_general_path_on_benchy(tmp_path, monkeypatch):
    lines = (PYGCD_DATA / "benchy.gcode").read_text().splitlines(keepends=True)[:20000]
    path = tmp_path / "benchy-head.gcode"
    path.write_text("".join(lines))
    fast = concatenate(ingest.iter_moves(str(path), None, START))
    monkeypatch.setattr(gcode, "FAST", gcode.re.compile(r"(?!)"))
    monkeypatch.setattr(gcode, "FAST_M", gcode.re.compile(r"(?!)"))
    general = concatenate(ingest.iter_moves(str(path), None, START))
    assert len(fast) > 10000
    for a, b in zip(fast.fields(), general.fields()):
        assert np.array_equal(a, b)
