"""Point trajectories: CSV and JSON files, and (n, 3) arrays (the nav_msgs/Path adapter's).

All in SI: positions in m, feeds in m/s. The machine moves from its start position to the first
point, then through each point in turn; a point's feed is that of the move ending at it. Points
repeating the one before are dropped (no zero-length moves); e stays where it starts.

CSV: one point a line, `x, y, z[, feed_m_s]`; an optional first header row naming the columns
`x, y, z[, feed]` (or `x_m, y_m, z_m[, feed_m_s]`); blank lines allowed. Rows without a feed use
IngestOptions.point_feed_m_s. Read line by line in constant memory.

JSON (read whole; use CSV for very long paths):
    {"points": [[x, y, z], [x, y, z, feed_m_s], ...], "feed_m_s": 0.05}
`feed_m_s` is the default for 3-element points (else IngestOptions.point_feed_m_s). Errors are
located at the offending point (or key) by line and column; decode errors at json's lineno/colno.
"""
from __future__ import annotations

import bisect
import json
import math
import re
from typing import Iterator

import numpy as np

from motion_planner.ingest.errors import ErrorLog, JobError
from motion_planner.ingest.machine_view import MachineView, view_of
from motion_planner.ingest.moves import MoveBatch
from motion_planner.ingest.options import IngestOptions
from motion_planner.ingest.source import MAX_LINE, TOO_LONG, read_lines, too_long_message
from motion_planner.ingest.words import CONTROL

NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
HEADERS = (("x", "x_m"), ("y", "y_m"), ("z", "z_m"), ("feed", "feed_m_s"))
JSON_KEYS = ("points", "feed_m_s")
WHITESPACE = re.compile(r"[ \t\n\r]*")


def point_batch(previous, xyz: np.ndarray, feeds: np.ndarray, lines: np.ndarray,
                options: IngestOptions) -> MoveBatch:
    """Moves from `previous` (x, y, z, e) through the rows of xyz, repeats dropped."""
    previous = np.asarray(previous, dtype=float)
    ends = np.column_stack([xyz, np.full(len(xyz), previous[3])])
    before = np.vstack([previous[None, :], ends[:-1]])
    keep = np.any(ends != before, axis=1)
    ends = ends[keep]
    starts = np.vstack([previous[None, :], ends])[:-1]
    n = len(ends)
    return MoveBatch.from_arrays(starts, ends, feeds[keep], line=lines[keep],
                                 current_scale=np.full(n, options.current_scale),
                                 didt_scale=np.full(n, options.didt_scale))


def batches_from_rows(previous, rows: np.ndarray, options: IngestOptions) -> list[MoveBatch]:
    """rows (n, 5) of x, y, z, feed, line -> batches of at most batch_size moves."""
    out = []
    for first in range(0, len(rows), options.batch_size):
        chunk = rows[first:first + options.batch_size]
        batch = point_batch(previous, chunk[:, :3], chunk[:, 3], chunk[:, 4].astype(np.int64), options)
        if len(batch):
            out.append(batch)
            previous = batch.end[-1]
    return out


def moves_from_points(positions, feed_m_s, machine=None, options: IngestOptions | None = None,
                      source: str = "<points>") -> list[MoveBatch]:
    """(n, 3) positions (m) and a feed (m/s, scalar or one per point) -> MoveBatches from the
    machine's start position. Raises JobError; an error's line is the point's 1-based index and
    its column the coordinate's (4 for the feed)."""
    options = options or IngestOptions()
    view, log = view_of(machine), ErrorLog(source, options.max_errors)
    xyz, feeds = _point_arrays(positions, feed_m_s, log)
    if log.total == 0:
        _check_point_arrays(xyz, feeds, view, log)
    log.raise_if_any()
    rows = np.column_stack([xyz, feeds, np.arange(1, len(xyz) + 1)])
    return batches_from_rows(view.start, rows, options)


def _point_arrays(positions, feed_m_s, log: ErrorLog) -> tuple[np.ndarray, np.ndarray]:
    try:
        xyz = np.asarray(positions, dtype=float)
        if xyz.size == 0:
            xyz = np.zeros((0, 3))
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ValueError(f"got shape {xyz.shape}")
        feeds = np.broadcast_to(np.asarray(feed_m_s, dtype=float), (len(xyz),)).astype(float)
    except (TypeError, ValueError) as error:
        log.add(1, 1, "", f"points must be an (n, 3) array of numbers and the feed a number or "
                          f"one per point: {error}")
        return np.zeros((0, 3)), np.zeros(0)
    return xyz, feeds


def _check_point_arrays(xyz: np.ndarray, feeds: np.ndarray, view: MachineView, log: ErrorLog) -> None:
    for row, axis in zip(*np.nonzero(~np.isfinite(xyz))):
        log.add(int(row) + 1, int(axis) + 1, repr(float(xyz[row, axis])), f"{'xyz'[axis]} is not finite")
    for row in np.flatnonzero(~(np.isfinite(feeds) & (feeds > 0))):
        log.add(int(row) + 1, 4, repr(float(feeds[row])), "feed must be a finite number > 0 m/s")
    for row in view.outside_rows(xyz):
        axis = view.outside(*xyz[row])
        log.add(int(row) + 1, axis + 1, repr(float(xyz[row, axis])), _outside_message(view, xyz[row], axis))


def _outside_message(view: MachineView, point, axis: int) -> str:
    return (f"outside the work volume of {view.name}: {'xyz'[axis]} = {point[axis]:.6g} m, "
            f"not in [{view.lower[axis]:.6g}, {view.upper[axis]:.6g}] m")


class PointReader:
    """What CSV and JSON readers share: the view, the log, the move rows -> batches."""

    def __init__(self, path: str, view: MachineView, options: IngestOptions, log: ErrorLog):
        self.path, self.view, self.options, self.log = path, view, options, log
        self.line_count = 0
        self.ignored: dict = {}
        self.skipped: dict = {}
        self.previous = view.start

    def _point(self, values: list[float], columns: list[int], lineno: int) -> tuple | None:
        """(x, y, z, feed, line) from 3 or 4 checked numbers, or None after logging why."""
        feed = values[3] if len(values) > 3 else self.options.point_feed_m_s
        if feed is None:
            self.log.add(lineno, columns[-1], "", "no feed: give a 4th value (m/s) or point_feed_m_s")
            return None
        if not feed > 0:
            self.log.add(lineno, columns[3], str(feed), "feed must be > 0 m/s")
            return None
        axis = self.view.outside(*values[:3])
        if axis >= 0:
            self.log.add(lineno, columns[axis], str(values[axis]), _outside_message(self.view, values, axis))
            return None
        return values[0], values[1], values[2], feed, lineno

    def _emit(self, rows: list, strict: bool) -> Iterator[MoveBatch]:
        if strict:
            self.log.raise_if_any()
        if not rows:
            return
        for batch in batches_from_rows(self.previous, np.array(rows, dtype=float), self.options):
            self.previous = batch.end[-1]
            yield batch


class CsvReader(PointReader):
    def __init__(self, *args):
        super().__init__(*args)
        self.width: int | None = None   # fields a row, set by the header or the first row

    def batches(self, strict: bool) -> Iterator[MoveBatch]:
        rows: list = []
        for lineno, text in enumerate(read_lines(self.path), 1):
            self.line_count = lineno
            row = self._row(text, lineno)
            if row is not None:
                rows.append(row)
            if len(rows) >= self.options.batch_size:
                yield from self._emit(rows, strict)
                rows = []
        yield from self._emit(rows, strict)
        if strict:
            self.log.raise_if_any()

    def _row(self, text: str, lineno: int) -> tuple | None:
        if text is TOO_LONG:
            self.log.add(lineno, MAX_LINE, "", too_long_message())
            return None
        text = text.rstrip("\n")
        control = CONTROL.search(text)
        if control:
            self.log.add(lineno, control.start() + 1, "", f"non-text byte 0x{ord(control.group()):02x}")
            return None
        if not text.strip(" \t"):
            return None
        fields, columns = _split(text)
        if self.width is None and not NUMBER.fullmatch(fields[0]):
            self._header(fields, columns, lineno)
            return None
        return self._values(fields, columns, lineno)

    def _header(self, fields: list[str], columns: list[int], lineno: int) -> None:
        self.width = len(fields)
        names = [f.lower() for f in fields]
        if len(names) not in (3, 4) or any(n not in HEADERS[i] for i, n in enumerate(names)):
            self.log.add(lineno, columns[0], fields[0], "header must name the columns x, y, z[, feed_m_s]")

    def _values(self, fields: list[str], columns: list[int], lineno: int) -> tuple | None:
        if self.width is None:
            self.width = len(fields)
        if len(fields) != self.width or len(fields) not in (3, 4):
            self.log.add(lineno, columns[0], fields[0],
                         f"{len(fields)} fields; rows hold x, y, z[, feed_m_s] ({self.width or 3} here)")
            return None
        values = []
        for field, column in zip(fields, columns):
            if not NUMBER.fullmatch(field) or not math.isfinite(float(field)):
                self.log.add(lineno, column, field, f"not a finite number: {field!r}")
                return None
            values.append(float(field))
        return self._point(values, columns, lineno)


def _split(text: str) -> tuple[list[str], list[int]]:
    """Comma-separated fields, stripped, with the 1-based column where each one's text starts."""
    fields, columns, start = [], [], 0
    for raw in text.split(","):
        stripped = raw.strip(" \t")
        lead = len(raw) - len(raw.lstrip(" \t"))
        fields.append(stripped)
        columns.append(start + min(lead, len(raw)) + 1)
        start += len(raw) + 1
    return fields, columns


class JsonReader(PointReader):
    def batches(self, strict: bool) -> Iterator[MoveBatch]:
        with open(self.path, encoding="utf-8-sig", errors="surrogateescape") as stream:
            text = stream.read()
        self.line_count = text.count("\n") + (0 if text.endswith("\n") or not text else 1)
        rows = self._rows(text)
        yield from self._emit(rows, strict)
        if strict:
            self.log.raise_if_any()

    def _rows(self, text: str) -> list:
        try:
            document = json.loads(text)
        except json.JSONDecodeError as error:
            # at the end of the text json points past the final newline: keep to the last line
            self.log.add(*_Locator(text)(min(error.pos, len(text.rstrip("\n")))), "", f"JSON: {error.msg}")
            return []
        if not isinstance(document, dict) or not isinstance(document.get("points"), list):
            self.log.add(1, 1, "", 'a point file holds an object {"points": [[x, y, z], ...]}')
            return []
        keys, elements = _json_locations(text)
        where = _Locator(text)
        for key in document:
            if key not in JSON_KEYS:
                self.log.add(*where(keys[key]), key, f"unknown key {key!r} (known: {', '.join(JSON_KEYS)})")
        default = document.get("feed_m_s")
        if default is not None and not (_is_number(default) and math.isfinite(default) and default > 0):
            self.log.add(*where(keys["feed_m_s"]), str(default), "feed_m_s must be a number > 0")
            return []
        rows = []
        for point, offset in zip(document["points"], elements):
            row = self._json_point(point, default, where(offset))
            if row is not None:
                rows.append(row)
        return rows

    def _json_point(self, point, default, location: tuple[int, int]) -> tuple | None:
        lineno, column = location
        if not (isinstance(point, list) and len(point) in (3, 4)
                and all(_is_number(v) and math.isfinite(v) for v in point)):
            self.log.add(lineno, column, json.dumps(point)[:40], "a point is [x, y, z] or [x, y, z, feed_m_s] "
                                                               "of finite numbers")
            return None
        values = [float(v) for v in point]
        if len(values) == 3 and default is not None:
            values.append(float(default))
        return self._point(values, [column] * 4, lineno)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class _Locator:
    """Character offset -> (line, column), both 1-based."""

    def __init__(self, text: str):
        self.newlines = [m.start() for m in re.finditer("\n", text)]

    def __call__(self, offset: int) -> tuple[int, int]:
        line = bisect.bisect_left(self.newlines, offset)
        line_start = self.newlines[line - 1] + 1 if line else 0
        return line + 1, offset - line_start + 1


def _json_locations(text: str) -> tuple[dict[str, int], list[int]]:
    """Offsets of the top-level values by key, and of each element of "points" (the last one,
    as json.loads keeps the last of repeated keys). The text is known to be valid JSON."""
    decoder = json.JSONDecoder()
    keys: dict[str, int] = {}
    elements: list[int] = []
    pos = WHITESPACE.match(text, 0).end() + 1
    while True:
        pos = WHITESPACE.match(text, pos).end()
        if text[pos] == "}":
            return keys, elements
        key, pos = decoder.raw_decode(text, pos)
        pos = WHITESPACE.match(text, WHITESPACE.match(text, pos).end() + 1).end()
        keys[key] = pos
        if key == "points" and text[pos] == "[":
            elements, pos = _array_elements(text, pos, decoder)
        else:
            pos = decoder.raw_decode(text, pos)[1]
        pos = WHITESPACE.match(text, pos).end()
        if text[pos] == ",":
            pos += 1


def _array_elements(text: str, pos: int, decoder: json.JSONDecoder) -> tuple[list[int], int]:
    offsets = []
    pos = WHITESPACE.match(text, pos + 1).end()
    while text[pos] != "]":
        offsets.append(pos)
        pos = WHITESPACE.match(text, decoder.raw_decode(text, pos)[1]).end()
        if text[pos] == ",":
            pos = WHITESPACE.match(text, pos + 1).end()
    return offsets, pos + 1
