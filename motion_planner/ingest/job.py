"""Job files by extension, and the two passes over them.

Pass 1, validate_job, reads the whole file and gathers every error and the summary; pass 2,
iter_moves, streams the moves and raises JobError at the first batch boundary after an error.
Both run the same reader, so they agree.
"""
from __future__ import annotations

import os
from dataclasses import replace
from typing import Iterator

from motion_planner.ingest.errors import ErrorLog
from motion_planner.ingest.gcode import GcodeInterpreter
from motion_planner.ingest.machine_view import view_of
from motion_planner.ingest.moves import MoveBatch
from motion_planner.ingest.ngc_program import NgcProgram, needs_program
from motion_planner.ingest.options import IngestOptions
from motion_planner.ingest.points import CsvReader, JsonReader
from motion_planner.ingest.source import read_lines
from motion_planner.ingest.summary import CheckResult, Summary

GCODE_FLAVORS = {".gcode": "reprap", ".g": "reprap", ".gco": "reprap",
                 ".nc": "linuxcnc", ".ngc": "linuxcnc", ".tap": "linuxcnc"}
POINT_READERS = {".csv": CsvReader, ".json": JsonReader}
EXTENSIONS = (*GCODE_FLAVORS, *POINT_READERS)


class GcodeReader:
    """A G-code file. A LinuxCNC-flavour file that uses parameters, expressions or O-words is
    read whole and run by ngc_program.NgcProgram; any other file streams line by line."""

    def __init__(self, path: str, view, options: IngestOptions, log: ErrorLog, flavor: str):
        self.path, self.view, self.log, self.options = path, view, log, options
        self.interpreter = GcodeInterpreter(view, options, flavor, log)
        self.program: NgcProgram | None = None
        if flavor == "linuxcnc" and needs_program(read_lines(path)):
            folders = (os.path.dirname(os.path.abspath(path)), *view.gcode.subroutine_path)
            self.program = NgcProgram(self.interpreter, log, list(read_lines(path)),
                                      options.max_executed_lines, folders)

    def batches(self, strict: bool) -> Iterator[MoveBatch]:
        if self.program is not None:
            return self.program.batches(strict)
        return self.interpreter.batches(read_lines(self.path), strict)

    def details(self) -> dict:
        """What the check summary reports beyond moves: warnings, pauses, program messages."""
        it = self.interpreter
        return {"warned": dict(it.warned), "warnings": list(it.warnings),
                "pauses": [{"line": line, "code": code} for line, code in it.pauses],
                "feed_overrides": [{"line": line, "factor": factor} for line, factor in it.feed_overrides],
                "messages": [{"line": line, "kind": kind, "text": text}
                             for line, kind, text in (self.program.messages if self.program else [])]}

    def explain_outside(self, low, high) -> None:
        """Say in the first error whether the program fits the machine at all (no placement
        does when it spans more than the travel) or only where it is placed."""
        first, view = self.interpreter.first_outside, self.view
        if first is None:
            return
        span = [h - l for l, h in zip(low, high)]
        travel = [u - l for l, u in zip(view.lower, view.upper)]
        too_big = [f"{'xyz'[a]} {span[a]:.6g} m > {travel[a]:.6g} m" for a in range(3) if span[a] > travel[a]]
        if too_big:
            note = (f"; the program fits no placement on {view.name}: it spans more than the travel "
                    f"({', '.join(too_big)}), {self.interpreter.outside_count} move(s) outside in all")
        else:
            note = (f"; the program's extent fits {view.name}'s travel: move its origin (G54/G10 L2, "
                    f"G92) to place it inside; {self.interpreter.outside_count} move(s) outside in all")
        errors = self.log.errors
        index = next(i for i, e in enumerate(errors) if e is first)
        amended = replace(first, message=first.message + note)
        del errors[index]
        errors.insert(0, amended)

    @property
    def line_count(self) -> int:
        return self.interpreter.line_count

    @property
    def ignored(self) -> dict:
        return self.interpreter.ignored

    @property
    def skipped(self) -> dict:
        return self.interpreter.skipped


def open_reader(path: str, machine=None, options: IngestOptions | None = None):
    """The reader for path's format (by extension, case-insensitive); ValueError if unknown."""
    options = options or IngestOptions()
    extension = os.path.splitext(path)[1].lower()
    view, log = view_of(machine), ErrorLog(path, options.max_errors)
    if extension in GCODE_FLAVORS:
        return GcodeReader(path, view, options, log, options.flavor or GCODE_FLAVORS[extension])
    if extension in POINT_READERS:
        return POINT_READERS[extension](path, view, options, log)
    raise ValueError(f"{path}: unknown job format {extension or '(no extension)'!r} "
                     f"(known: {' '.join(EXTENSIONS)})")


def validate_job(path: str, machine=None, options: IngestOptions | None = None) -> CheckResult:
    """Pass 1: read all of the job; every error (up to max_errors) and the summary."""
    reader = open_reader(path, machine, options)
    summary = Summary(reader.view.start)
    for batch in reader.batches(strict=False):
        summary.add(batch)
    details = {}
    if isinstance(reader, GcodeReader):
        reader.explain_outside(summary.low, summary.high)
        details = reader.details()
    return summary.result(reader.log, reader.line_count, reader.ignored, reader.skipped, **details)


def iter_moves(path: str, machine=None, options: IngestOptions | None = None) -> Iterator[MoveBatch]:
    """Pass 2: the job's MoveBatches, read as they are asked for. Raises JobError on meeting an
    error, before handing out any batch that holds or follows it; call validate_job first."""
    return open_reader(path, machine, options).batches(strict=True)
