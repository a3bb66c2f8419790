"""Job ingest, free of ROS: G-code and point trajectories -> MoveBatch in machine metres.

    validate_job(path, machine=None, options=None) -> CheckResult    pass 1: all errors, summary
    iter_moves(path, machine=None, options=None) -> Iterator[MoveBatch]   pass 2: raises JobError
    moves_from_points(positions, feed_m_s, machine=None, options=None) -> list[MoveBatch]

Formats by extension: .gcode .g .gco (RepRap flavour) and .nc .ngc .tap (LinuxCNC flavour) are
G-code (gcode.py documents what is supported and the policies; an RS274NGC program with
parameters and O-words runs through ngc_program.py; docs/gcode.md has the table of codes);
.csv and .json are point files (points.py). Units end here: mm, inch and per-minute feeds
become m and m/s.
"""
from motion_planner.ingest.errors import GcodeError, JobError
from motion_planner.ingest.job import EXTENSIONS, iter_moves, open_reader, validate_job
from motion_planner.ingest.moves import MoveBatch
from motion_planner.ingest.options import IngestOptions
from motion_planner.ingest.points import moves_from_points
from motion_planner.ingest.summary import CheckResult

__all__ = ["CheckResult", "EXTENSIONS", "GcodeError", "IngestOptions", "JobError", "MoveBatch",
           "iter_moves", "moves_from_points", "open_reader", "validate_job"]
