"""Helpers shared by the test_ingest_* files (no tests here): run job text through the ingest."""
from __future__ import annotations

import dataclasses
import functools
import importlib.resources
from pathlib import Path

import numpy as np

from machine_models.config import load_machine
from motion_planner import ingest
from motion_planner.ingest.moves import MoveBatch
from motion_planner.ingest.source import read_lines

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "gcode"   # CI keeps a copy of shared/ beside the clone
PYGCD_DATA = importlib.resources.files("pyGCodeDecode").joinpath("examples/data")
MM = 0.001


@functools.lru_cache(maxsize=None)
def machine(name: str):
    return load_machine(name)


def machine_starting_at(name: str, start) -> object:
    return dataclasses.replace(machine(name), start_position_m=np.asarray(start, dtype=float))


def write(directory: Path, text, name: str = "job.gcode") -> str:
    path = directory / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return str(path)


def check(directory: Path, text, name: str = "job.gcode", machine=None, **options) -> ingest.CheckResult:
    return ingest.validate_job(write(directory, text, name), machine, ingest.IngestOptions(**options))


def moves(directory: Path, text, name: str = "job.gcode", machine=None, **options) -> MoveBatch:
    """All moves of a valid job in one batch (asserting that pass 1 agrees it is valid)."""
    path = write(directory, text, name)
    result = ingest.validate_job(path, machine, ingest.IngestOptions(**options))
    assert result.ok, [str(e) for e in result.errors]
    return concatenate(ingest.iter_moves(path, machine, ingest.IngestOptions(**options)))


def concatenate(batches) -> MoveBatch:
    out = MoveBatch.empty()
    for batch in batches:
        out = out.concatenate(batch)
    return out


def only_error(directory: Path, text, name: str = "job.gcode", machine=None, **options) -> ingest.GcodeError:
    result = check(directory, text, name, machine, **options)
    assert not result.ok and len(result.errors) == 1, [str(e) for e in result.errors]
    return result.errors[0]


def located(error: ingest.GcodeError) -> tuple:
    return error.line, error.column, error.word


def assert_contiguous(batch: MoveBatch, start=None) -> None:
    if start is not None:
        assert np.array_equal(batch.start[0], start)
    assert np.array_equal(batch.start[1:], batch.end[:-1])


def file_lines(path) -> list[str]:
    """The lines as the ingest numbers them, without their newline."""
    return [line.rstrip("\n") for line in read_lines(str(path))]


def assert_errors_located(result: ingest.CheckResult, path) -> None:
    """Every error has line >= 1 and a column within its line (or just past its end)."""
    lines = file_lines(path) if result.errors else []
    for error in result.errors:
        assert 1 <= error.line <= max(len(lines), 1), str(error)
        length = len(lines[error.line - 1]) if lines else 0
        assert 1 <= error.column <= length + 1, (str(error), length)
        assert error.message and error.file == str(path)
