"""Agreement with pyGCodeDecode on total job time, on its bundled slicer files.

Both sides plan the same file: pyGCodeDecode with its prusa_mini preset (p_acc 1250 mm/s^2,
jerk 8 mm/s) and its `junction_deviation` firmware model, ours parsed by motion_planner.ingest
and planned with trapezoid.pygcd.matched_settings. Matched means (see pygcd.py):
one path acceleration, no axis limits (pyGCodeDecode parses vX..vE and M203 but never applies
them), d = 0.414 jerk^2 / p_acc, the corner angle from xyz only, direction changes under 18
degrees at full speed and over 162 a stop, and a look-ahead as long as the file.

Differences that remain, and how the comparison handles them:
- M204 P (print acceleration) is applied by pyGCodeDecode mid-file; our ingest ignores
  M201-M205 (the machine configuration sets the limits) and MoveBatch has no acceleration, so
  M204/M205 lines are removed from the copy both sides read. Benchy switches between 600 and
  1000 mm/s^2 over 9,000 times, so without this the times cannot be compared.
- G0 runs at the modal F in pyGCodeDecode and at the machine's rapid rate here: the files used
  have no G0 (brace.gcode, full of them, is left out).
- G28 is ignored by pyGCodeDecode; here (homing="start") it is a rapid to the start position and
  a stop, a zero-length move when the job starts there, as these do. G4 without P or S is nothing
  to pyGCodeDecode and a stop here (once, near the end of benchy and cubhelix).
- pyGCodeDecode resolves speed mismatches by recomputing neighbours (planner_block.
  self_correction), we by reverse and forward passes: the same plan, measured to agree to
  about 1e-14 relative on these files.
The assertion is the issue's 2%; the measured difference is printed and recorded.
"""
import importlib.resources
import os

import pytest

pygcd = pytest.importorskip("pyGCodeDecode.gcode_interpreter")

from machine_models.config import load_machine  # noqa: E402
from motion_planner import ingest  # noqa: E402
from motion_planner.trapezoid import plan_moves  # noqa: E402
from motion_planner.trapezoid.pygcd import matched_settings  # noqa: E402

DATA = importlib.resources.files("pyGCodeDecode").joinpath("examples/data")
P_ACC, JERK = 1250.0, 8.0   # prusa_mini preset
SLOW = pytest.mark.skipif(not os.environ.get("MOTION_CONTROL_SLOW_TESTS"),
                          reason="about a minute: set MOTION_CONTROL_SLOW_TESTS=1")


def matched_copy(name, directory, max_lines=None):
    """The file without M204/M205 lines (and cut after max_lines lines)."""
    lines = (DATA / name).read_text().splitlines()[:max_lines]
    kept = [line for line in lines if not line.startswith(("M204", "M205"))]
    path = directory / name
    path.write_text("\n".join(kept) + "\n")
    return path


def pygcodedecode_job_time(path):
    setup = pygcd.setup(presets_file=DATA / "printer_presets.yaml", printer="prusa_mini",
                        firmware="junction_deviation")
    setup.set_initial_position({"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0})
    simulation = pygcd.simulation(gcode_path=path, initial_machine_setup=setup, verbosity_level=0)
    return float(simulation.blocklist[-1].get_segments()[-1].t_end)


def our_job_time(path):
    machine, settings = matched_settings(load_machine("corexy_printer"), P_ACC, JERK)
    moves = ingest.iter_moves(str(path), None, ingest.IngestOptions(homing="start"))
    return float(plan_moves(machine, moves, settings).duration.sum())


def assert_agrees(path, record_property):
    theirs, ours = pygcodedecode_job_time(path), our_job_time(path)
    difference = ours / theirs - 1.0
    record_property("relative_difference", difference)
    print(f"{path.name}: pyGCodeDecode {theirs:.3f} s, ours {ours:.3f} s, difference {difference:+.2e}")
    assert abs(difference) < 0.02


@pytest.mark.parametrize("name, max_lines", [("triangle.gcode", None), ("bee.gcode", None),
                                             ("cubhelix.gcode", None), ("benchy.gcode", 6000)])
def test_job_time_agrees_with_pygcodedecode(name, max_lines, tmp_path, record_property):
    assert_agrees(matched_copy(name, tmp_path, max_lines), record_property)


@SLOW
def test_whole_benchy_agrees_with_pygcodedecode(tmp_path, record_property):
    assert_agrees(matched_copy("benchy.gcode", tmp_path), record_property)
