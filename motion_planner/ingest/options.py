"""Ingest options, shared by G-code and point files."""
from __future__ import annotations

import math
from dataclasses import dataclass

from motion_planner.ingest.errors import MAX_ERRORS

HOMING = ("error", "start")
FLAVORS = ("reprap", "linuxcnc")


@dataclass(frozen=True)
class IngestOptions:
    chordal_tolerance_m: float = 2e-6   # arc linearisation, as GRBL and LinuxCNC (0.002 mm)
    batch_size: int = 4096              # moves per MoveBatch
    current_scale: float = 1.0          # effort fractions written on every move
    didt_scale: float = 1.0
    homing: str = "error"               # G28/G29: "error", or "start" (see gcode.py)
    flavor: str | None = None           # G4 P in ms ("reprap") or s ("linuxcnc"); None: by extension
    point_feed_m_s: float | None = None  # feed for point rows that carry none
    max_errors: int = MAX_ERRORS
    max_executed_lines: int = 1_000_000  # RS274NGC loops: more executed lines is a runaway program

    def __post_init__(self):
        if not (math.isfinite(self.chordal_tolerance_m) and self.chordal_tolerance_m > 0):
            raise ValueError(f"chordal_tolerance_m must be > 0, got {self.chordal_tolerance_m!r}")
        if int(self.batch_size) != self.batch_size or self.batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {self.batch_size!r}")
        for name in ("current_scale", "didt_scale"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        if self.homing not in HOMING:
            raise ValueError(f"homing must be one of {', '.join(HOMING)}, got {self.homing!r}")
        if self.flavor is not None and self.flavor not in FLAVORS:
            raise ValueError(f"flavor must be one of {', '.join(FLAVORS)} or None, got {self.flavor!r}")
        feed = self.point_feed_m_s
        if feed is not None and not (math.isfinite(feed) and feed > 0):
            raise ValueError(f"point_feed_m_s must be > 0, got {feed!r}")
        if int(self.max_executed_lines) != self.max_executed_lines or self.max_executed_lines < 1:
            raise ValueError(f"max_executed_lines must be a positive integer, got {self.max_executed_lines!r}")
        if self.max_errors < 1:
            raise ValueError(f"max_errors must be >= 1, got {self.max_errors!r}")
