"""Job files by extension, and the two passes over them.

Pass 1, validate_job, reads the whole file and gathers every error and the summary; pass 2,
iter_moves, streams the moves and raises JobError at the first batch boundary after an error.
Both run the same reader, so they agree.
"""
from __future__ import annotations

import os
from typing import Iterator

from motion_planner.ingest.errors import ErrorLog
from motion_planner.ingest.gcode import GcodeInterpreter
from motion_planner.ingest.machine_view import view_of
from motion_planner.ingest.moves import MoveBatch
from motion_planner.ingest.options import IngestOptions
from motion_planner.ingest.points import CsvReader, JsonReader
from motion_planner.ingest.source import read_lines
from motion_planner.ingest.summary import CheckResult, Summary

GCODE_FLAVORS = {".gcode": "reprap", ".g": "reprap", ".gco": "reprap",
                 ".nc": "linuxcnc", ".ngc": "linuxcnc", ".tap": "linuxcnc"}
POINT_READERS = {".csv": CsvReader, ".json": JsonReader}
EXTENSIONS = (*GCODE_FLAVORS, *POINT_READERS)


class GcodeReader:
    def __init__(self, path: str, view, options: IngestOptions, log: ErrorLog, flavor: str):
        self.path, self.view, self.log = path, view, log
        self.interpreter = GcodeInterpreter(view, options, flavor, log)

    def batches(self, strict: bool) -> Iterator[MoveBatch]:
        return self.interpreter.batches(read_lines(self.path), strict)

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
    return summary.result(reader.log, reader.line_count, reader.ignored, reader.skipped)


def iter_moves(path: str, machine=None, options: IngestOptions | None = None) -> Iterator[MoveBatch]:
    """Pass 2: the job's MoveBatches, read as they are asked for. Raises JobError on meeting an
    error, before handing out any batch that holds or follows it; call validate_job first."""
    return open_reader(path, machine, options).batches(strict=True)
